"""``atlas-balance reproduce``: each numeric claim of the note beside the measured value."""

from __future__ import annotations

from ..analysis.reproduce import claims_table, reproduce
from .common import print_json


def register(sub) -> None:
    p = sub.add_parser("reproduce", help="check every numeric claim of the design note")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--verbose", action="store_true", help="show the note's words, rules and details")
    p.set_defaults(func=run)


def run(args) -> int:
    claims = reproduce()
    n_pass = sum(c.passed for c in claims)
    if args.json:
        print_json({"claims": [c.to_dict() for c in claims], "passed": n_pass, "total": len(claims),
                    "all_passed": n_pass == len(claims)})
    else:
        print(claims_table(claims))
        if args.verbose:
            for c in claims:
                print(f"\n{c.key}: {c.note}\n  rule: {c.rule}" + (f"\n  {c.detail}" if c.detail else ""))
        print(f"\n{n_pass}/{len(claims)} claims reproduced")
    return 0
