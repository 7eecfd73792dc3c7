"""``atlas-balance figures --out DIR``: the note's Figs 5-16 as PNG files."""

from __future__ import annotations

from .common import add_params_arg, check_output_folder, params_from_args


def register(sub) -> None:
    p = sub.add_parser("figures", help="write the note's Figs 5-16 as PNG files")
    p.add_argument("--out", default="atlas-balance-output", metavar="DIR", help="output folder")
    add_params_arg(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..plotting.figures import note_figures, save_figures

    check_output_folder(args.out, "--out")  # before any work; its parent must exist
    params = params_from_args(args)
    written = save_figures(note_figures(params), args.out)
    for path in written:
        print(path)
    return 0
