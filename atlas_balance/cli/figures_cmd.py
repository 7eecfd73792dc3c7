"""``atlas-balance figures --out DIR``: the note's Figs 5-16 as PNG files.

For the note's example the runs are the note's; for another model (``--params``) they are
scaled to it (analysis.experiments: the robot's default gains, a start lean of half its
capture bound, the square wave scaled by its waist inertia), and the command says so on
stderr. A run that did not balance is named on stderr and in its figures; the exit status
stays 0 (the figures were written).
"""

from __future__ import annotations

import sys

from .common import add_params_arg, check_output_folder, params_from_args


def register(sub) -> None:
    p = sub.add_parser("figures", help="write the note's Figs 5-16 as PNG files")
    p.add_argument("--out", default="atlas-balance-output", metavar="DIR", help="output folder")
    add_params_arg(p)
    p.set_defaults(func=run)


def _warn(message: str) -> None:
    print(f"figures: {message}", file=sys.stderr, flush=True)


def run(args) -> int:
    from ..analysis import experiments as ex
    from ..plotting.figures import note_figures, save_figures

    check_output_folder(args.out, "--out")  # before any work; its parent must exist
    params = params_from_args(args)
    if not ex.is_note_example(params):
        x0 = ex.figure_start(params)
        _warn(f"not the note's example ({params.robot} model): runs start at q1 = {x0[0]:.4g} rad "
              f"({ex.START_CAPTURE_FRACTION:g} x the capture bound at +-{ex.NOTE_WAIST_RANGE:g} rad waist range) "
              f"with the robot's default gains; the Figs 6-7 square wave is scaled x{ex.oscillation_scale(params):.3g}")
    written = save_figures(note_figures(params, report=_warn), args.out)
    for path in written:
        print(path)
    return 0
