"""The ``atlas-balance`` command: a thin layer that parses, calls one library function, writes
files and returns an exit code. Each subcommand lives in its own module here."""

from __future__ import annotations

import importlib
import sys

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


def main(argv=None) -> int:
    _CompileNotice().install()
    parser = build_parser()
    args = parser.parse_args(join_negative_values(list(sys.argv[1:] if argv is None else argv)))
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except USER_ERRORS as exc:
        return fail(str(exc))
    except KeyboardInterrupt:
        return fail("interrupted")
    except BrokenPipeError:  # output piped into e.g. `head`: stop quietly
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
