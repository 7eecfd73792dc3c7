"""The ``atlas-balance`` command: a thin layer that parses, calls one library function, writes
files and returns an exit code. Each subcommand lives in its own module here.

Exit status: 0 done; 2 bad input (one line on stderr), or interrupted (Ctrl-C); 143 (128 +
SIGTERM, what a shell reports for a terminated process) when terminated by SIGTERM, e.g. by a
job scheduler or ``timeout``. SIGTERM is handled like Ctrl-C: it raises :class:`Terminated` (a
KeyboardInterrupt) in the main thread, so every cleanup of an interrupt runs (temporary output
files removed, local worker processes stopped, Dask futures cancelled) and one line is printed:
``atlas-balance: error: terminated (SIGTERM)``."""

from __future__ import annotations

import importlib
import signal
import sys
import threading

from .common import USER_ERRORS, ArgumentParser, fail, join_negative_values

# subcommand modules, in the order shown by --help
SUBCOMMANDS = ("demo", "simulate", "reproduce", "figures", "roa", "limit", "compare", "tune",
               "robustness", "identify", "atlas")


def build_parser() -> ArgumentParser:
    from .. import __version__

    parser = ArgumentParser(
        prog="atlas-balance",
        description="Balance recovery of a humanoid on one foot by the waist alone (acrobot model).",
    )
    parser.add_argument("--version", action="version", version=f"atlas-balance {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=ArgumentParser)
    for name in SUBCOMMANDS:
        importlib.import_module(f"{__name__}.{name}_cmd").register(sub)
    return parser


class _CompileNotice:
    """Say once on stderr when numba starts compiling kernels (the first run after an install;
    later runs load them from numba's cache), so a first run is never a silent wait."""

    def __init__(self):
        self.said = False

    def install(self):
        try:
            from numba.core import event
        except ImportError:  # pragma: no cover - numba is a core dependency
            return self
        outer = self

        class Listener(event.Listener):
            def on_start(self, ev):
                if not outer.said:
                    outer.said = True
                    print("atlas-balance: compiling the numba kernels (first run only, up to about a minute; "
                          "later runs load them from the cache)...", file=sys.stderr, flush=True)

            def on_end(self, ev):
                pass

        event.register("numba:compile", Listener())
        return self


TERMINATED = 128 + signal.SIGTERM  # 143


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived: raised in the main thread like Ctrl-C's KeyboardInterrupt."""


_terminated = False


def _on_sigterm(signum, frame):
    global _terminated
    if _terminated:  # a second SIGTERM while cleaning up: the first is being handled
        return
    _terminated = True
    raise Terminated()


def _install_sigterm():
    """The SIGTERM handler while a command runs (main thread only; None elsewhere)."""
    global _terminated
    if threading.current_thread() is not threading.main_thread():
        return None
    _terminated = False
    return signal.signal(signal.SIGTERM, _on_sigterm)


def main(argv=None) -> int:
    _CompileNotice().install()
    parser = build_parser()
    args = parser.parse_args(join_negative_values(list(sys.argv[1:] if argv is None else argv)))
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    previous = _install_sigterm()
    try:
        return _run(args)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _run(args) -> int:
    try:
        try:
            return int(args.func(args) or 0)
        except USER_ERRORS as exc:
            if _terminated:  # e.g. a worker killed by the same SIGTERM, seen first
                raise Terminated() from None
            return fail(str(exc))
    except Terminated:
        fail("terminated (SIGTERM)")
        return TERMINATED
    except KeyboardInterrupt:
        return fail("interrupted")
    except BrokenPipeError:  # output piped into e.g. `head`: stop quietly
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
