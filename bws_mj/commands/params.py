"""bws params: print every parameter with its value, unit and source (or a TOML template).

The [design] section says what the gains were designed for: the controllers (an empty list:
not stated, any) and the control rate, the default rate of a run (0: not stated, computed
from the gains).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def add_parser(sub) -> None:
    p = sub.add_parser("params", help="list parameters (value, unit, source)", description=__doc__)
    p.add_argument("--params", type=Path, default=None, metavar="FILE", help="TOML overrides to apply")
    p.add_argument("--toml", action="store_true", help="print a TOML file of the values instead")
    p.set_defaults(run=run)


def _table_value(v: Any) -> str:
    """Returns v for the markdown table."""
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, str):
        return v
    if isinstance(v, (list, tuple)):
        if v and not isinstance(v[0], str):
            return ", ".join(f"{x:g}" for x in v)
        return ", ".join(v) if v else "(not stated: any)"
    return f"{v:g}"


def run(args: argparse.Namespace) -> int:
    # Here, not at the top: it loads numpy, which importing this module does not.
    from bws_mj.params import ParamSet, load_params

    params = load_params(args.params)
    values = params.to_dict()
    meta = {(r["section"], r["name"]): r for r in ParamSet.describe()}
    if args.toml:
        print(params.to_toml(), end="")
        return 0
    print("| section | name | value | unit | source |")
    print("|---|---|---|---|---|")
    for section, fields in values.items():
        for name, v in fields.items():
            r = meta[(section, name)]
            print(f"| {section} | {name} | {_table_value(v)} | {r['unit']} | {r['source']} |")
    return 0
