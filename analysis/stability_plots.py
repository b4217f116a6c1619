"""Returns the plots of the stability report (:mod:`analysis.stability_report`): the
sampled loop's eigenvalues in the z plane, the spectral radius against the control rate,
and the Lyapunov functions along the simulated runs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from analysis.gain_design import RADIUS_TARGET
from analysis.plotting import pyplot, save_figure
from bws_mj import stability as st
from bws_mj.params import ParamSet


def plot_all(out: Path, rep: dict[str, Any], params: ParamSet, controller: st.ControllerSpec,
             series: dict[str, dict[str, np.ndarray]], *, after_s: float) -> list[str]:
    """Writes the report's PNGs into ``out``; returns their names. ``series``: the Lyapunov
    series of each run, drawn from ``after_s`` [s] on."""
    plt = pyplot()
    files = [_eigenvalues_z(plt, out, rep), _radius_vs_rate(plt, out, rep, params, controller)]
    if series:
        files.append(_lyapunov(plt, out, series, after_s))
    return files


def _eigenvalues_z(plt: Any, out: Path, rep: dict[str, Any]) -> str:
    """z-plane at the control rate."""
    fig, ax = plt.subplots(figsize=(5, 5))
    th = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(th), np.sin(th), "k-", lw=0.8, label="|z| = 1")
    ax.plot(RADIUS_TARGET * np.cos(th), RADIUS_TARGET * np.sin(th), "k--", lw=0.8,
            label=f"|z| = {RADIUS_TARGET:g}")
    z = np.array([complex(a, b) for a, b, _ in rep["sampled"]["eigenvalues_z"]])
    ax.plot(z.real, z.imag, "rx", ms=8, label="closed-loop eigenvalues")
    ax.set_aspect("equal")
    ax.set_title(f"sampled loop at {rep['control_rate_hz']:g} Hz "
                 f"(radius {rep['sampled']['spectral_radius']:.4f})")
    ax.legend(fontsize=7, loc="lower left")
    return save_figure(fig, out / "eigenvalues_z.png", dpi=110).name


def _radius_vs_rate(plt: Any, out: Path, rep: dict[str, Any], params: ParamSet,
                    controller: st.ControllerSpec) -> str:
    """Radius against rate."""
    fmin = rep["minimum_rate"]["stable_hz"]
    rates = np.geomspace(0.5 * fmin, 50 * fmin, 80)
    rho = [st.spectral_radius(params, controller, f) for f in rates]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.semilogx(rates, rho, "b-")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.axhline(RADIUS_TARGET, color="k", ls="--", lw=0.8)
    ax.axvline(fmin, color="r", lw=0.8, label=f"minimum stable {fmin:.4g} Hz")
    ax.set_ylim(min(0.9, min(rho) - 0.01), min(1.5, max(rho) + 0.05))
    ax.set_xlabel("control rate [Hz]")
    ax.set_ylabel("spectral radius")
    ax.legend(fontsize=8)
    return save_figure(fig, out / "radius_vs_rate.png", dpi=110).name


def _lyapunov(plt: Any, out: Path, series: dict[str, dict[str, np.ndarray]],
              after_s: float) -> str:
    """Lyapunov functions: L and its rate against the proof's terms, a row per run."""
    n = len(series)
    fig, axes = plt.subplots(n, 2, figsize=(11, 2.4 * n), squeeze=False)
    for row, (key, s) in enumerate(series.items()):
        t = s["t_s"]
        sel = t >= after_s
        if not sel.any():
            axes[row, 0].set_title(f"{key}: ended before {after_s:g} s", fontsize=9)
            continue
        ax = axes[row, 0]
        ax.plot(t[sel], s["L_J"][sel] - (s["L_J"][sel].min() if "adaptive" in key else 0.0),
                "b-")
        ax.set_ylabel("L [J]" + (" - min" if "adaptive" in key else ""))
        ax.set_title(key, fontsize=9)
        ax = axes[row, 1]
        ax.plot(t[sel], s["L_dot_measured_W"][sel], "k-", lw=1.0, label="L' measured")
        ax.plot(t[sel], s["claimed_W"][sel], "g--", lw=0.8, label="-s^T K_D s (proof)")
        ax.plot(t[sel], s["cross_W"][sel], "r-", lw=0.8,
                label="a4 r s_p (theta_ad' - theta_a')")
        ax.plot(t[sel], s["disturbance_W"][sel], "m:", lw=0.8, label="s^T d (hidden torso)")
        pos = sel & (s["L_dot_measured_W"] > 0)
        ax.fill_between(t, 0, s["L_dot_measured_W"], where=pos, color="orange", alpha=0.4,
                        label="L' > 0")
        ax.set_ylabel("[W]")
        if row == 0:
            ax.legend(fontsize=6, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    return save_figure(fig, out / "lyapunov.png", dpi=100).name
