"""bws params: print every parameter with its value, unit and source (or a TOML template)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser("params", help="list parameters (value, unit, source)", description=__doc__)
    p.add_argument("--params", type=Path, default=None, metavar="FILE", help="TOML overrides to apply")
    p.add_argument("--toml", action="store_true", help="print a TOML file of the values instead")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from bws_mj.params import ParamSet, load_params

    params = load_params(args.params)
    values = params.to_dict()
    meta = {(r["section"], r["name"]): r for r in ParamSet.describe()}
    if args.toml:
        for section, fields in values.items():
            print(f"[{section}]")
            for name, v in fields.items():
                r = meta[(section, name)]
                val = ("true" if v else "false") if isinstance(v, bool) else repr(float(v))
                print(f"{name} = {val}  # [{r['unit']}] {r['source']}")
            print()
        return 0
    print("| section | name | value | unit | source |")
    print("|---|---|---|---|---|")
    for section, fields in values.items():
        for name, v in fields.items():
            r = meta[(section, name)]
            print(f"| {section} | {name} | {v:g} | {r['unit']} | {r['source']} |"
                  if not isinstance(v, bool) else f"| {section} | {name} | {v} | {r['unit']} | {r['source']} |")
    return 0
