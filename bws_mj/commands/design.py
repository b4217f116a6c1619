"""bws design: gains for a drive's rate and delay, accepted by margins over the rope range.

Writes DIR/gainset.toml (usable as --params; its [design] records the controller, rate,
delay, the margins reached and the rope range checked), DIR/design.md with its figures and
DIR/design.json. Exit 0: accepted; 3: no design of the controller meets the margins (the
best one is in the report and DIR/not_accepted.toml, no gainset.toml); 2: bad input.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from bws_mj.commands.common import out_path
from bws_mj.params import load_params

#: The highest control rate accepted [Hz].
MAX_RATE_HZ = 1.0e6


def _rate(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of Hz, got {text!r}") from None
    if not math.isfinite(v) or v <= 0 or v > MAX_RATE_HZ:
        raise argparse.ArgumentTypeError(
            f"expected a finite rate > 0 and <= {MAX_RATE_HZ:g} Hz, got {text!r}")
    return v


def _delay(text: str) -> int:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a whole number of periods, got {text!r}") from None
    if not math.isfinite(v) or v < 0 or v != int(v):
        raise argparse.ArgumentTypeError(
            f"expected a whole number of control periods >= 0, got {text!r}")
    return int(v)


def _nonneg(what: str):
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number ({what}), got {text!r}") from None
        if not math.isfinite(v) or v < 0:
            raise argparse.ArgumentTypeError(
                f"expected a finite number >= 0 ({what}), got {text!r}")
        return v

    return parse


def add_parser(sub) -> None:
    p = sub.add_parser("design", help="design gains for a drive's rate and delay, by margins",
                       description=__doc__)
    # Here, not at the top: it loads scipy, which importing this module does not.
    from analysis.drive_design import DESIGNERS

    p.add_argument("--params", type=Path, default=None, metavar="FILE",
                   help="TOML parameters of the device (bws params --toml), or a gain set name "
                        "(default: Table 1)")
    p.add_argument("--controller", choices=tuple(DESIGNERS), required=True,
                   help="controller to design")
    p.add_argument("--control-rate", type=_rate, required=True, metavar="HZ",
                   help=f"the drive's control rate [Hz] (> 0, <= {MAX_RATE_HZ:g})")
    p.add_argument("--delay-periods", type=_delay, default=1, metavar="N",
                   help="control periods between a measurement and its torque (default 1)")
    p.add_argument("--torque-limit", type=_nonneg("N m"), default=None, metavar="NM",
                   help="the servo's torque limit [N m] (default multibody.servo_torque_limit_nm)")
    p.add_argument("--force-noise", type=_nonneg("N RMS"), default=0.0, metavar="N",
                   help="force-sensor noise [N RMS] the filters and the check assume (default 0)")
    p.add_argument("--torso-noise", type=_nonneg("m RMS"), default=0.0, metavar="M",
                   help="torso-sensor noise [m RMS] (default 0)")
    for flag, field, unit in (("--min-gain-margin", "min_gain_margin_db", "dB"),
                              ("--min-phase-margin", "min_phase_margin_deg", "deg"),
                              ("--min-delay-margin", "min_delay_margin_periods", "periods"),
                              ("--min-modulus-margin", "min_modulus_margin", "-")):
        p.add_argument(flag, type=float, default=None, dest=field, metavar="X",
                       help=f"acceptance target [{unit}] (default design.{field} of --params)")
    p.add_argument("--no-plots", action="store_true", help="write no PNG files")
    p.add_argument("--no-simulate", action="store_true",
                   help="skip the 20 s simulated check on the lumped plant")
    p.add_argument("--mujoco", action="store_true",
                   help="also run the design 20 s on the MuJoCo plant with every effect, on the "
                        "tendon and the sectioned rope (about a minute)")
    p.add_argument("--out", type=out_path, required=True, metavar="DIR", help="output directory")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an --out that holds an older design whole")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    # Here, not at the top: it loads scipy, which importing this module does not.
    from analysis import drive_design as dd, loop_margins as lm
    from analysis.design_report import write
    from bws_mj.results import study_root

    t0 = time.perf_counter()
    params = load_params(args.params)
    over = {k: getattr(args, k) for k in ("min_gain_margin_db", "min_phase_margin_deg",
                                          "min_delay_margin_periods", "min_modulus_margin")
            if getattr(args, k) is not None}
    if over:  # validated by [design] (a negative margin: exit 2 naming the field)
        params = params.replace({"design": {**params.to_dict()["design"], **over}})
    umax = (params.multibody.servo_torque_limit_nm if args.torque_limit is None
            else args.torque_limit)
    spec = dd.DesignSpec(args.control_rate, args.delay_periods, float(umax), args.force_noise,
                         args.torso_noise, lm.MarginTargets.of(params))
    design = dd.make_design(params, args.controller, spec)  # bad input: nothing written
    sim = None if args.no_simulate else dd.simulate(design, keep=not args.no_plots)
    mj = dd.simulate_mujoco(design) if args.mujoco else None
    with study_root(args.out, overwrite=args.overwrite):
        rep = write(design, params, args.out, sim=sim, plots=not args.no_plots,
                    elapsed_s=time.perf_counter() - t0, mujoco=mj)
    w = rep["worst"]
    print(f"{args.controller} at {args.control_rate:g} Hz, {args.delay_periods} period(s) of "
          f"delay: GM {min(w['gain_margin_up_db'], w['gain_margin_down_db']):.2f} dB, PM "
          f"{w['phase_margin_deg']:.1f} deg, delay margin {w['delay_margin_periods']:.2f} "
          f"periods, modulus {w['modulus_margin']:.3f}, radius {w['radius']:.5f} (rope "
          f"{spec.targets.rope_scale_low:g}-{spec.targets.rope_scale_high:g}x)")
    if sim is not None:
        print(f"simulated max |force error| {sim['max_force_error_n']:.3f} N (lumped, delay, "
              f"limit, noise), predicted {design.predicted['max_estimate_n']:.3f} N")
    for r in mj or []:
        print(f"MuJoCo, every effect, {r['rope']} rope: max |force error| "
              f"{r['max_force_error_n']:.3f} N ({r['ended']})")
    if not design.met:
        print(f"bws design: the margins are not met ({'; '.join(design.failures[:4])}); the "
              f"best design is in {args.out}/design.md and not_accepted.toml", file=sys.stderr)
        return 3
    print(f"-> {args.out}/gainset.toml", file=sys.stderr)
    return 0
