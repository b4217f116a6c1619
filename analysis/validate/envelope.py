"""Returns the validity envelope of ``bws validate``: where over torso amplitude and stride
frequency the lumped model predicts the MuJoCo plant's maximum force error; its map and
its markdown table.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from analysis.plotting import pyplot
from analysis.report import Figures, table
from analysis.validate.common import PlantFactory, lumped_factory
from bws_mj.params import ParamSet
from bws_mj.runner import RunStore
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario
from controllers import make_controller

#: The two MuJoCo configurations of the validity envelope: the mechanical effects with the
#: paper's kinematic torso, and the same with the compliant patient. Sensor and actuator
#: artefacts and the assumed friction magnitudes are left out: they do not follow the gait.
ENVELOPES: dict[str, dict[str, Any]] = {
    "kinematic torso": {"trolley1_mass": True, "rope_slack": True, "rope_damping": True},
    "compliant patient": {
        "trolley1_mass": True,
        "rope_slack": True,
        "rope_damping": True,
        "compliant": True,
    },
}
#: The compensation variant of the envelope runs (the paper's experimental one).
COMPENSATION = "partial"
#: Log rate [Hz] of the envelope runs.
LOG_RATE_HZ = 500.0


def envelope(
    params: ParamSet,
    make_plant: PlantFactory,
    *,
    quick: bool,
    rate_hz: float,
    effects: dict[str, Any],
    name: str,
    store: RunStore,
    controller: str = "model-based",
    seed: int = 0,
) -> dict[str, Any]:
    """Returns the grid of lumped vs MuJoCo maximum force error over torso amplitude and stride
    frequency.

    Each cell's runs are saved in ``store`` as envelope_NAME_Acm_FHz_lumped / _mujoco.
    """
    return envelope_result(submit_envelope(params, make_plant, quick=quick, rate_hz=rate_hz,
                                           effects=effects, name=name, store=store,
                                           controller=controller, seed=seed))


def submit_envelope(
    params: ParamSet,
    make_plant: PlantFactory,
    *,
    quick: bool,
    rate_hz: float,
    effects: dict[str, Any],
    name: str,
    store: RunStore,
    controller: str = "model-based",
    seed: int = 0,
) -> dict[str, Any]:
    """Returns the handles of :func:`envelope`'s runs, submitted to ``store`` in its order,
    with what :func:`envelope_result` needs."""
    fraction = params.validation.envelope_fraction
    p2p = np.array([0.01, 0.035, 0.06]) if quick else np.linspace(0.01, 0.06, 6)
    freqs = np.array([0.5, 1.5]) if quick else np.linspace(0.5, 1.5, 5)
    ratio = params.torso.peak_to_peak_m() / params.torso.amplitude_m
    dur, w0 = (4.0, 2.0) if quick else (9.0, 5.0)
    dt = 1.0 / rate_hz
    cells = []
    for a in p2p:
        for f in freqs:
            p = params.replace(
                {"torso": {"amplitude_m": float(a / ratio), "stride_frequency_hz": float(f)}}
            )
            sc = Scenario("constant", COMPENSATION, dur, window_start_s=w0)
            tag = f"envelope_{name}_{100 * a:.1f}cm_{f:g}Hz"
            lum = store.submit(
                RunSpec.of(p, sc, control_rate_hz=rate_hz, log_rate_hz=LOG_RATE_HZ),
                make_controller=partial(make_controller, controller, p, dt),
                make_plant=partial(lumped_factory, p, dt),
                name=f"{tag}_lumped",
            )
            mj = store.submit(
                RunSpec.of(p, sc, control_rate_hz=rate_hz, log_rate_hz=LOG_RATE_HZ),
                make_controller=partial(make_controller, controller, p, dt),
                make_plant=partial(make_plant, p, dt, seed=seed, **effects),
                name=f"{tag}_mujoco",
            )
            cells.append((float(a), float(f), lum, mj))
    return {
        "name": name,
        "controller": controller,
        "compensation": COMPENSATION,
        "rate_hz": rate_hz,
        "mujoco_effects": effects,
        "fraction": fraction,
        "window_s": [w0, dur],
        "cells": cells,
        "peak_to_peak_m": p2p.tolist(),
        "stride_frequency_hz": freqs.tolist(),
    }


def envelope_result(pending: dict[str, Any]) -> dict[str, Any]:
    """Returns :func:`envelope`'s grid from its submitted runs."""
    fraction = pending["fraction"]
    cells = []
    for a, f, lum_h, mj_h in pending["cells"]:
        lum, mj = lum_h.result(), mj_h.result()
        el, em = lum.metrics["max_force_error_N"], mj.metrics["max_force_error_N"]
        rel = (
            abs(el - em) / em
            if (el is not None and em not in (None, 0.0) and mj.metrics["stable"])
            else None
        )
        cells.append(
            {
                "peak_to_peak_m": a,
                "stride_frequency_hz": f,
                "lumped_max_force_error_N": el,
                "mujoco_max_force_error_N": em,
                "mujoco_stable": mj.metrics["stable"],
                "mujoco_verdict": mj.metrics["verdict"],
                "mujoco_reasons": mj.metrics["reasons"],
                "mujoco_min_rope_force_N": mj.metrics["min_rope_force_N"],
                "relative_difference": rel,
                "within": bool(rel is not None and rel <= fraction),
            }
        )
    return {**pending, "cells": cells, "flag": envelope_flag(cells, fraction)}


def envelope_flag(cells: list[dict[str, Any]], fraction: float) -> str | None:
    """Returns what the report flags of an envelope: the cells where the lumped prediction
    is outside ``fraction`` of MuJoCo's maximum force error, with their range of relative
    differences, and the cells where MuJoCo diverged; None where every cell is within."""
    out = [c["relative_difference"] for c in cells
           if c["relative_difference"] is not None and not c["within"]]
    diverged = sum(not c["mujoco_stable"] for c in cells)
    parts = []
    if out:
        parts.append(
            f"the lumped prediction is outside the {100 * fraction:g} % envelope in {len(out)} of "
            f"{len(cells)} cells (relative differences "
            f"{100 * min(out):.0f}-{100 * max(out):.0f} %)")
    if diverged:
        parts.append(f"MuJoCo diverged in {diverged} of {len(cells)} cells")
    return "; ".join(parts) if parts else None


def plot_envelope(figures: Figures, env: dict[str, Any]) -> Path:
    """Writes the validity-envelope map; returns its path."""
    plt = pyplot()
    a = np.array(env["peak_to_peak_m"]) * 100
    f = np.array(env["stride_frequency_hz"])
    grid = np.full((len(a), len(f)), np.nan)
    for c in env["cells"]:
        i = int(np.argmin(abs(a - c["peak_to_peak_m"] * 100)))
        j = int(np.argmin(abs(f - c["stride_frequency_hz"])))
        grid[i, j] = np.nan if c["relative_difference"] is None else 100 * c["relative_difference"]
    fig, ax = plt.subplots(figsize=(7, 5))
    im = ax.pcolormesh(
        f, a, grid, shading="nearest", cmap="RdYlGn_r", vmin=0, vmax=4 * 100 * env["fraction"]
    )
    for c in env["cells"]:
        txt = (
            "diverged"
            if not c["mujoco_stable"]
            else (
                "n/a"
                if c["relative_difference"] is None
                else f"{100 * c['relative_difference']:.1f}%"
            )
        )
        ax.text(
            c["stride_frequency_hz"],
            c["peak_to_peak_m"] * 100,
            txt + (" ✓" if c["within"] else ""),
            ha="center",
            va="center",
            fontsize=8,
        )
    fig.colorbar(im, label="|lumped - MuJoCo| / MuJoCo max force error [%]")
    ax.set_xlabel("stride frequency [Hz]")
    ax.set_ylabel("torso excursion, peak to peak [cm]")
    ax.set_title(
        f"Validity envelope, {env['name']} (✓: within {100 * env['fraction']:g} %)\n"
        f"{env['controller']}, {env['compensation']}, {env['rate_hz']:g} Hz",
        fontsize=10,
    )
    return figures.save(fig, f"envelope_{env['name'].replace(' ', '_')}.png")


def _verdict_note(verdict: str) -> str:
    """Returns ", MuJoCo verdict ..." for a cell whose MuJoCo run is not ok, else ""."""
    if verdict == "ok":
        return ""
    return f", MuJoCo verdict {'**failed**' if verdict == 'failed' else verdict}"


def envelope_markdown(env: dict[str, Any]) -> str:
    """Returns one envelope's caption and table (a cell per amplitude and stride frequency)."""
    f = env["stride_frequency_hz"]
    caption = (
        f"**{env['name']}.** Lumped prediction of the maximum force error against the MuJoCo plant "
        f"with {', '.join(k for k, v in env['mujoco_effects'].items() if v)}; {env['controller']}, "
        f"{env['compensation']} compensation, {env['rate_hz']:g} Hz, window t = "
        f"{env['window_s'][0]:g}-{env['window_s'][1]:g} s. Each cell: lumped / MuJoCo max |F "
        f"error| [N], relative difference, ✓ within {100 * env['fraction']:g} %."
    )
    rows = []
    for a in env["peak_to_peak_m"]:
        row = [f"{100 * a:.1f}"]
        for c in (c for c in env["cells"] if c["peak_to_peak_m"] == a):
            if c["relative_difference"] is None:
                row.append("MuJoCo diverged" if not c["mujoco_stable"] else "n/a")
            else:
                row.append(
                    f"{c['lumped_max_force_error_N']:.3g} / {c['mujoco_max_force_error_N']:.3g}, "
                    f"{100 * c['relative_difference']:.1f} %{' ✓' if c['within'] else ''}"
                    + _verdict_note(c.get("mujoco_verdict", "ok"))
                )
        rows.append(row)
    flag = env.get("flag")
    if flag:
        caption += f" **Flag: {flag}.**"
    return "\n".join(
        [caption, ""] + table(["peak to peak [cm] \\\\ stride [Hz]"] + [f"{x:g}" for x in f], rows)
    )
