"""The ``atlas-balance`` command: a thin layer that parses, calls one library function, writes
files and returns the exit status: 0 done; 2 bad input (one line on stderr) or Ctrl-C; 143
(128 + SIGTERM, as a shell reports it) when terminated, e.g. by a job scheduler or ``timeout``.

SIGTERM raises :class:`Terminated` (a KeyboardInterrupt) in the main thread, so every cleanup of
an interrupt runs; from then on no output is committed (:func:`atlas_balance.output.request_stop`:
code that swallows the interrupt, as casadi's callbacks do, publishes nothing). A watchdog thread
woken by the signal itself (``signal.set_wakeup_fd``) exits 143 after ``GRACE`` s if the orderly
stop has not. Compiled code holding the GIL (a numba chunk: about a second) delays both."""

from __future__ import annotations

import importlib
import os
import signal
import socket
import sys
import threading
import warnings

from ..output import clear_stop, remove_temporaries, request_stop
from .common import USER_ERRORS, ArgumentParser, fail, join_negative_values, split_ros_args, user_code_failure

# subcommand modules, in the order shown by --help
SUBCOMMANDS = ("demo", "simulate", "reproduce", "figures", "roa", "limit", "compare", "tune",
               "robustness", "identify", "calibrate", "atlas", "ros")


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
GRACE = 10.0  # s from SIGTERM to the emergency exit, when the orderly stop has not ended the process


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived: raised in the main thread like Ctrl-C's KeyboardInterrupt."""


_terminated = False
_interrupted = False


def _on_sigint(signum, frame):
    """Ctrl-C as Python's own handler does it (KeyboardInterrupt), remembered: an exception raised
    by a signal handler inside a C extension's callback reaches the command as that extension's
    error (rclpy's take_message: "RuntimeError: Unable to convert call argument"), and the flag
    still says what it was."""
    global _interrupted
    _interrupted = True
    raise KeyboardInterrupt


def _on_sigterm(signum, frame):
    global _terminated
    if _terminated:  # a second SIGTERM while cleaning up: the first is being handled
        return
    _terminated = True
    request_stop("terminated (SIGTERM)")
    raise Terminated()


def _emergency_exit() -> None:
    """The main thread did not stop in time: clean up from this thread and leave."""
    remove_temporaries()
    executors = sys.modules.get("atlas_balance.simulation.executors")
    if executors is not None:
        try:
            executors.shutdown_pools(now=True)
        except Exception:
            pass
    try:
        sys.stderr.write("atlas-balance: error: terminated (SIGTERM)\n")
        sys.stderr.flush()
    except Exception:
        pass
    os._exit(TERMINATED)


def _watch(sock, done: threading.Event) -> None:
    """Woken by every signal with a Python handler (the wakeup fd gets its number at once,
    even while the main thread runs compiled code); after a SIGTERM, wait GRACE seconds for
    the orderly stop, then exit."""
    while not done.is_set():
        try:
            data = sock.recv(64)
        except OSError:
            return
        if not data or done.is_set():
            return
        if signal.SIGTERM in data and not done.wait(GRACE):
            _emergency_exit()


def _install_sigterm():
    """The SIGTERM handler and its watchdog while a command runs (main thread only); returns
    the function that restores what was there (None off the main thread)."""
    global _terminated, _interrupted
    if threading.current_thread() is not threading.main_thread():
        return None
    _terminated = _interrupted = False
    clear_stop()
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    # Ctrl-C keeps Python's behaviour (and stays ignored where it was: a background job)
    previous_int = signal.getsignal(signal.SIGINT)
    if previous_int is signal.default_int_handler:
        signal.signal(signal.SIGINT, _on_sigint)
    done = threading.Event()
    try:
        r, w = socket.socketpair()
        w.setblocking(False)
        old_fd = signal.set_wakeup_fd(w.fileno(), warn_on_full_buffer=False)
    except (OSError, ValueError):
        r = w = None
    else:
        threading.Thread(target=_watch, args=(r, done), name="atlas-balance-sigterm", daemon=True).start()

    def restore():
        done.set()
        if w is not None:
            signal.set_wakeup_fd(old_fd)
            try:
                w.send(b"\0")  # wake the watchdog, which sees done and returns
            except OSError:
                pass
            w.close()
            r.close()
        signal.signal(signal.SIGTERM, previous)
        if previous_int is signal.default_int_handler:
            signal.signal(signal.SIGINT, previous_int)
        clear_stop()

    return restore


def _one_line_warnings(show_others):
    """A ``warnings.showwarning`` that prints the package's own warnings as one line on stderr,
    like its errors (Python's format adds the file and the source line that warned, which say
    nothing to a command-line user), and hands every other warning to ``show_others``."""

    def show(message, category, filename, lineno, file=None, line=None):
        if getattr(category, "__module__", "").startswith("atlas_balance"):
            print(f"atlas-balance: warning: {message}", file=sys.stderr if file is None else file, flush=True)
        else:
            show_others(message, category, filename, lineno, file, line)

    return show


def main(argv=None) -> int:
    with warnings.catch_warnings():  # restores the warning display after the command
        warnings.showwarning = _one_line_warnings(warnings.showwarning)
        _CompileNotice().install()
        parser = build_parser()
        try:
            argv, ros_args = split_ros_args(list(sys.argv[1:] if argv is None else argv))
        except USER_ERRORS as exc:
            return fail(str(exc))
        args = parser.parse_args(join_negative_values(argv))
        if not getattr(args, "func", None):
            parser.print_help()
            return 2
        if ros_args is not None and not getattr(args, "takes_ros_args", False):
            return fail("--ros-args are a ROS node's: `atlas-balance ros controller` and `atlas-balance ros sim` take "
                        "them")
        args.ros_args = ros_args or []
        return _run_guarded(args)


def run_script(parser, run, argv=None) -> int:
    """A script's main (scripts/): ``run(args)`` for the arguments ``parser`` reads, with the
    command line's rules: bad input one line and exit 2, SIGTERM one line and exit 143."""
    args = parser.parse_args(argv)
    args.func = run
    return _run_guarded(args)


def _run_guarded(args) -> int:
    """:func:`_run` with SIGTERM turned into the orderly stop for its duration."""
    restore = _install_sigterm()
    try:
        return _run(args)
    finally:
        if restore is not None:
            restore()


def _run(args) -> int:
    try:
        try:
            status = int(args.func(args) or 0)
        except USER_ERRORS as exc:
            if _terminated:  # e.g. a worker killed by the same SIGTERM, seen first
                raise Terminated() from None
            return fail(str(exc))
        if _terminated:  # the interrupt was swallowed on the way (and no output committed after it)
            raise Terminated()
        return status
    except KeyboardInterrupt:  # Ctrl-C, or SIGTERM (Terminated, or a refused commit after it)
        if _terminated:
            fail("terminated (SIGTERM)")
            return TERMINATED
        return fail("interrupted")
    except BrokenPipeError:  # output piped into e.g. `head`: stop quietly
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as exc:  # a user's module:factory controller failing as it runs: one line
        # a signal's exception that a C extension turned into its own error on the way (rclpy)
        if _terminated:
            fail("terminated (SIGTERM)")
            return TERMINATED
        if _interrupted:
            return fail("interrupted")
        message = user_code_failure(exc)
        if message is None:
            raise
        return fail(message)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
