"""A small text progress bar on stderr, shown only when stderr is a terminal.

``ProgressBar(total)`` then ``update(done)`` (and ``close()``); with ``enabled=False`` or a
non-terminal stream it prints nothing, so piped output and logs stay clean.
"""

from __future__ import annotations

import sys
import time


class ProgressBar:
    def __init__(self, total: int, label: str = "", stream=None, enabled: bool | None = None,
                 width: int = 30, min_interval: float = 0.2):
        self.total = max(int(total), 1)
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        if enabled is None:
            isatty = getattr(self.stream, "isatty", None)
            enabled = bool(isatty and isatty())
        self.enabled = enabled
        self.width = width
        self.min_interval = min_interval
        self.t0 = time.perf_counter()
        self._last = -1.0
        self._shown = False
        self.done = 0

    def update(self, done: int, total: int | None = None) -> None:
        if total is not None:
            self.total = max(int(total), 1)
        self.done = int(done)
        if not self.enabled:
            return
        now = time.perf_counter()
        if self.done < self.total and now - self._last < self.min_interval:
            return
        self._last = now
        frac = min(self.done / self.total, 1.0)
        fill = int(round(frac * self.width))
        el = now - self.t0
        eta = (el / frac - el) if frac > 0 else float("nan")
        eta_s = f"{eta:5.0f}s" if eta == eta else "    ?s"
        self.stream.write(f"\r{self.label} [{'#' * fill}{'.' * (self.width - fill)}] "
                          f"{self.done}/{self.total} {100 * frac:5.1f}% eta {eta_s}")
        self.stream.flush()
        self._shown = True

    def close(self) -> None:
        if self.enabled and self._shown:
            self.stream.write("\n")
            self.stream.flush()
            self._shown = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
