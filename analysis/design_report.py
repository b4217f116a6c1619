"""Returns the files of ``bws design``: DIR/gainset.toml (or DIR/not_accepted.toml),
DIR/design.md with its figures, DIR/design.json."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from analysis import loop_margins as lm
from analysis.drive_design import Design, other_parameters as dd_other
from analysis.plotting import pyplot
from analysis.report import Figures, figure_links, markdown, table, write_report
from bws_mj.params import ParamSet


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return json.dumps(list(v))
    return repr(float(v))


def gainset_text(design: Design, base: ParamSet, *, accepted: bool) -> str:
    """Returns the TOML of the design: the sections the design sets, and every other
    section where the parameters it was designed on differ from Table 1 (the device)."""
    meta = {(r["section"], r["name"]): r for r in ParamSet.describe()}
    s = design.spec
    w = design.worst
    head = [
        (f"# bws design: {design.controller} at {s.control_rate_hz:g} Hz, "
        f"{s.delay_periods} period(s) of delay, servo limit {s.torque_limit_nm:g} N m."),
        (f"# Margins over the rope {s.targets.rope_scale_low:g}-{s.targets.rope_scale_high:g}x: "
        f"GM {min(w['gain_margin_up_db'], w['gain_margin_down_db']):.2f} dB, "
        f"PM {w['phase_margin_deg']:.1f} deg, delay {w['delay_margin_periods']:.2f} periods, "
        f"modulus {w['modulus_margin']:.3f}, radius {w['radius']:.5f}."),
    ]
    if not accepted:
        head.append("# NOT ACCEPTED: these gains miss the margin targets (see design.md); "
                    "design.margins_met = false.")
    sections = dict(design.sections)
    default = ParamSet().to_dict()
    for name, values in base.to_dict().items():
        if name in sections or name == "design":
            continue
        diff = {k: v for k, v in values.items() if default[name].get(k) != v}
        if diff:
            sections[name] = diff
    lines = head + [""]
    for name, values in sections.items():
        lines.append(f"[{name}]")
        for k, v in values.items():
            key = "controller" if (name, k) == ("design", "controllers") else k
            r = meta.get((name, k), {"unit": "", "source": ""})
            lines.append(f"{key} = {_toml_value(v)}  # [{r['unit']}]")
        lines.append("")
    return "\n".join(lines)


def _fmt(v: float, spec: str = ".2f") -> str:
    return "inf" if not math.isfinite(v) else f"{v:{spec}}"


def margin_rows(ms: list[lm.Margins]) -> list[list[str]]:
    """Returns one table row per rope scale."""
    return [[f"{m.rope_scale:g}", _fmt(m.gain_margin_up_db), _fmt(m.gain_margin_down_db),
             _fmt(m.phase_margin_deg, ".1f"), _fmt(m.delay_margin_periods),
             _fmt(m.delay_margin_s * 1e3, ".3f"), _fmt(m.modulus_margin, ".3f"),
             _fmt(m.crossover_hz, ".1f"), f"{m.radius:.5f}"] for m in ms]


MARGIN_HEADER = ["rope x", "GM up [dB]", "GM down [dB]", "PM [deg]", "delay margin [periods]",
                 "delay margin [ms]", "modulus margin", "crossover [Hz]", "radius"]


@dataclass(frozen=True)
class _Loop:
    """The loop responses the figures draw: frequencies f [Hz] of the grid, L(e^jwT) per
    rope scale, and the nominal scale's margins."""

    f: np.ndarray
    curves: dict[float, np.ndarray]
    nominal: lm.Margins


def _figures(design: Design, out: Path, sim: dict[str, Any] | None) -> list[Path]:
    plt = pyplot()
    figs = Figures(out)
    s = design.spec
    T = 1.0 / s.control_rate_hz
    wT = lm.frequency_grid(3000)
    f = wT / (2 * math.pi * T)
    scales = [m.rope_scale for m in design.margins]
    curves = {sc: lm.loop_response(lm.sampled_plant(design.params, s.control_rate_hz,
                                                    s.delay_periods, rope_scale=sc),
                                   design.linear, wT) for sc in scales}
    nominal = 1.0 if 1.0 in curves else scales[len(scales) // 2]
    loop = _Loop(f, curves, next(m for m in design.margins if m.rope_scale == nominal))
    _bode(plt, figs, loop)
    th = np.linspace(0, 2 * np.pi, 200)
    mm = s.targets.modulus_margin
    _nyquist(plt, figs, loop, th, mm)
    _sensitivity(plt, figs, loop, mm)
    _poles(plt, figs, design, th)
    if sim is not None and "t" in sim:
        _force_error(plt, figs, design, sim)
    return figs.paths


def _bode(plt: Any, figs: Figures, loop: _Loop) -> None:
    f, m_nom = loop.f, loop.nominal
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for sc, L in loop.curves.items():
        a1.semilogx(f, 20 * np.log10(np.abs(L)), label=f"rope {sc:g}x", lw=1)
        a2.semilogx(f, np.degrees(np.angle(L)), lw=1)
    a1.axhline(0, color="k", lw=0.5)
    if math.isfinite(m_nom.crossover_hz):
        for a in (a1, a2):
            a.axvline(m_nom.crossover_hz, color="gray", ls=":", lw=0.8)
    a1.set_ylabel("|L| [dB]")
    a1.set_title(f"loop broken at the torque input (nominal: GM {_fmt(m_nom.gain_margin_up_db)}/"
                 f"{_fmt(m_nom.gain_margin_down_db)} dB, PM {_fmt(m_nom.phase_margin_deg, '.1f')} "
                 f"deg, delay {_fmt(m_nom.delay_margin_periods)} periods, modulus "
                 f"{m_nom.modulus_margin:.2f})", fontsize=8)
    a1.legend(fontsize=7)
    a2.axhline(-180, color="k", lw=0.5)
    a2.axhline(180, color="k", lw=0.5)
    a2.set_ylabel("angle L [deg]")
    a2.set_xlabel("frequency [Hz]")
    figs.save(fig, "bode.png")


def _nyquist(plt: Any, figs: Figures, loop: _Loop, th: np.ndarray, mm: float) -> None:
    fig, ax = plt.subplots(figsize=(6, 6))
    for sc, L in loop.curves.items():
        Lc = np.where(np.abs(L) > 10, 10 * L / np.abs(L), L)
        ax.plot(Lc.real, Lc.imag, lw=1, label=f"rope {sc:g}x")
    ax.plot(-1 + mm * np.cos(th), mm * np.sin(th), "r--", lw=0.8, label=f"|1+L| = {mm:g}")
    ax.plot([-1], [0], "rx")
    ax.set_xlim(-3, 1.5)
    ax.set_ylim(-2.5, 2.5)
    ax.set_aspect("equal")
    ax.set_title("Nyquist of L (|L| clipped at 10)", fontsize=9)
    ax.legend(fontsize=7)
    figs.save(fig, "nyquist.png")


def _sensitivity(plt: Any, figs: Figures, loop: _Loop, mm: float) -> None:
    """|S| and |T|."""
    f = loop.f
    fig, ax = plt.subplots(figsize=(8, 4))
    for sc, L in loop.curves.items():
        ax.semilogx(f, 20 * np.log10(np.abs(1 / (1 + L))), lw=1, label=f"|S| rope {sc:g}x")
        ax.semilogx(f, 20 * np.log10(np.abs(L / (1 + L))), lw=1, ls="--", label=f"|T| rope {sc:g}x")
    ax.axhline(-20 * math.log10(mm) if mm > 0 else 0, color="r", lw=0.6, ls=":")
    ax.set_ylim(-60, 15)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("[dB]")
    ax.legend(fontsize=6, ncol=2)
    figs.save(fig, "sensitivity.png")


def _poles(plt: Any, figs: Figures, design: Design, th: np.ndarray) -> None:
    s = design.spec
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(np.cos(th), np.sin(th), "k", lw=0.6)
    for sc in [m.rope_scale for m in design.margins]:
        ev = np.linalg.eigvals(lm.closed_loop_matrix(
            lm.sampled_plant(design.params, s.control_rate_hz, s.delay_periods, rope_scale=sc),
            design.linear))
        ax.plot(ev.real, ev.imag, "x", ms=5, label=f"rope {sc:g}x")
    ax.set_aspect("equal")
    ax.set_title("closed-loop poles (z plane)", fontsize=9)
    ax.legend(fontsize=7)
    figs.save(fig, "poles.png")


def _force_error(plt: Any, figs: Figures, design: Design, sim: dict[str, Any]) -> None:
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(sim["t"], sim["force_error"], lw=0.6,
            label="simulated (lumped, delay, limit, noise)")
    b = design.predicted["max_estimate_n"]
    ax.axhline(b, color="r", ls="--", lw=0.8, label=f"predicted max {b:.2f} N")
    ax.axhline(-b, color="r", ls="--", lw=0.8)
    w0 = sim["window_s"][0]
    ax.axvline(w0, color="gray", ls=":", lw=0.8)
    lim = 4 * max(b, sim["max_force_error_n"], 0.1)
    ax.set_ylim(-lim, lim)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("F_ref - F [N]")
    ax.legend(fontsize=7)
    figs.save(fig, "force_error.png")


def write(design: Design, base: ParamSet, out: Path, *, sim: dict[str, Any] | None,
          plots: bool = True, elapsed_s: float | None = None,
          mujoco: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """Writes the design's files into ``out``; returns the JSON report."""
    out = Path(out)
    accepted = design.met
    toml_name = "gainset.toml" if accepted else "not_accepted.toml"
    (out / toml_name).write_text(gainset_text(design, base, accepted=accepted), encoding="utf-8")
    s = design.spec
    w = design.worst
    paths = _figures(design, out, sim) if plots else []
    simrow = {k: v for k, v in (sim or {}).items() if k not in ("t", "force_error", "torque")}
    data = {
        "controller": design.controller, "control_rate_hz": s.control_rate_hz,
        "delay_periods": s.delay_periods, "torque_limit_nm": s.torque_limit_nm,
        "force_noise_n": s.force_noise_n, "torso_noise_m": s.torso_noise_m,
        "targets": s.targets.__dict__, "margins_met": accepted, "failures": design.failures,
        "worst": w, "margins": [m.as_dict() for m in design.margins],
        "predicted": design.predicted, "simulated": simrow, "candidates": design.candidates,
        "sections": design.sections, "file": toml_name, "elapsed_s": elapsed_s,
    }
    t = s.targets
    lines = [
        (f"# bws design: {design.controller}, {s.control_rate_hz:g} Hz, "
        f"{s.delay_periods} period(s) of delay"),
        "",
        (f"**{'ACCEPTED' if accepted else 'NOT ACCEPTED'}**: the margins "
        f"{'hold' if accepted else 'do not all hold'} over the rope "
        f"{t.rope_scale_low:g}-{t.rope_scale_high:g}x as stiff as the controller assumes "
        f"(targets: gain margin >= {t.gain_margin_db:g} dB both ways, phase margin >= "
        f"{t.phase_margin_deg:g} deg, delay margin >= {t.delay_margin_periods:g} period(s), "
        f"modulus margin >= {t.modulus_margin:g}, radius < 1)."),
        "",
        (f"Gains: `{toml_name}` ({design.candidates} candidate(s) judged). Servo limit "
        f"{s.torque_limit_nm:g} N m, force noise {s.force_noise_n:g} N RMS, torso-sensor noise "
        f"{s.torso_noise_m * 1e3:g} mm RMS."),
        "",
    ]
    if not accepted:
        lines += ["What misses the targets:", ""] + [f"- {f}" for f in design.failures] + [""]
    lines += ["## Margins (loop broken at the torque input, frequency response on a dense grid)",
              ""] + table(MARGIN_HEADER, margin_rows(design.margins)) + [""]
    p = design.predicted
    lines += [
        "## Force error (300 N constant, partial compensation, torso motion (101))", "",
        (f"- predicted (linear loop): torso bound {p['torso_bound_n']:.3f} N, force-noise RMS "
        f"{p['force_noise_rms_n']:.3f} N, torso-noise RMS {p['torso_noise_rms_n']:.3f} N; "
        f"estimate of the max {p['max_estimate_n']:.3f} N"),
    ]
    if simrow:
        lines.append(
            f"- simulated (lumped plant, the delay, the servo limit, the noises, "
            f"{simrow['window_s'][0]:g}-{simrow['window_s'][1]:g} s): max "
            f"{simrow['max_force_error_n']:.3f} N, RMS {simrow['rms_force_error_n']:.3f} N, peak "
            f"torque {simrow['peak_torque_nm']:.3f} N m")
    if mujoco:
        data["mujoco"] = mujoco
        lines += ["", ("MuJoCo plant, every effect (friction, force noise, quantisation, servo "
                  "limit, the measurement delay, compliant patient), 300 N, partial, 5-20 s:"), ""]
        lines += table(["rope", "ended", "max abs force error [N]", "RMS [N]",
                        "max abs torque after 5 s [N m]", "max abs torque [N m]"],
                       [[r["rope"], r["ended"], _fmt(r["max_force_error_n"] or math.nan, ".3f"),
                         _fmt(r["rms_force_error_n"] or math.nan, ".3f"),
                         _fmt(r["max_abs_torque_after_start_nm"] or math.nan, ".3f"),
                         _fmt(r["max_abs_torque_nm"] or math.nan, ".3f")] for r in mujoco])
    other = dd_other(design)
    data["other_parameters"] = [{"field": f, "scale": k, **m.as_dict()} for f, k, m in other]
    lines += ["", ("## Other parameters +-20 % (nominal rope; reported, not part of the "
              "acceptance)"), ""]
    lines += table(["device field x"] + MARGIN_HEADER[1:],
                   [[f"{f} {k:g}"] + r[1:] for (f, k, _), r in
                    zip(other, margin_rows([m for _, _, m in other]))])
    lines += [""] + figure_links(paths) + [""]
    if accepted:
        lines += ["Run it:", "", "```text",
                  (f"bws simulate --params {out / toml_name} --controller {design.controller} "
                  f"--compensation partial --duration 20 --out RUN"), "```", ""]
    write_report(out, "design", data, markdown(lines))
    return data
