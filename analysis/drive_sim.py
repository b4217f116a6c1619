"""Returns a run of a controller on the lumped plant as a fieldbus drive runs it: the torque
computed from y[k] acts N periods later, the servo clips it, the sensors add noise.

The lumped plant of ``bws_mj.plants.lumped`` (exact ZOH/FOH sampling, its own
``lumped_step``), the scenario's torso motion (101) and reference, a delay line of N
periods on the torque, Gaussian noise on the force (N RMS) and on the torso z (m RMS), the
servo's clip at ``torque_limit_nm``; the controller's own ``step`` (its compiled kernel).
The loop's driver (``bws_mj.loop``) has no torque delay on the lumped plant, hence this
small loop for ``bws design``'s verification.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from bws_mj.params import DEFAULTS, ParamSet
from bws_mj.plants.lumped import Discretization, initial_state, lumped_step
from bws_mj.scenarios import SV_MASK_Z, Scenario, reference, torso


def simulate_drive(params: ParamSet, ctrl: Any, control_rate_hz: float, *, delay_periods: int = 1,
                   duration_s: float = DEFAULTS.run.duration_s, reference_kind: str = "constant",
                   compensation: str = "partial", force_noise_n: float = 0.0,
                   torso_noise_m: float = 0.0, torque_limit_nm: float = 0.0, seed: int = 0,
                   rope_scale: float = 1.0, keep: bool = False,
                   window_start_s: float | None = None) -> dict[str, Any]:
    """Returns the max |force error| [N] over the scenario's window, the peak torque [N m]
    after its start, and (``keep``) the time series of t, force error and torque."""
    dev = dataclasses.replace(params.device, rope_stiffness_n_per_m=params.device
                              .rope_stiffness_n_per_m * rope_scale)
    T = 1.0 / control_rate_hz
    disc = Discretization.of(dev, T)
    scen = Scenario(reference=reference_kind, compensation=compensation, duration_s=duration_s,
                    window_start_s=window_start_s)
    sv = scen.vector(params)
    mask = sv[SV_MASK_Z : SV_MASK_Z + 3]
    steps = round(duration_s * control_rate_hz)
    rng = np.random.default_rng(seed)
    zp, ref, meas = np.zeros(3), np.zeros(3), np.zeros(7)
    torso(0.0, sv, zp)
    x = initial_state(zp)
    kl = dev.rope_stiffness_n_per_m
    queue = [0.0] * int(delay_periods)
    ctrl.reset()
    t_all = np.arange(steps) * T
    err = np.empty(steps)
    tq = np.empty(steps)
    for k in range(steps):
        t = t_all[k]
        torso(t, sv, zp)
        reference(t, sv, ref)
        F = kl * (2.0 * x[1] - zp[0])
        meas[0], meas[1] = x[0], x[2]
        meas[2] = F + (force_noise_n * rng.standard_normal() if force_noise_n > 0 else 0.0)
        meas[3] = kl * (2.0 * x[3] - zp[1])
        zs = zp[0] + (torso_noise_m * rng.standard_normal() if torso_noise_m > 0 else 0.0)
        meas[4] = mask[0] * zs
        meas[5] = mask[1] * zp[1]
        meas[6] = mask[2] * zp[2]
        err[k] = ref[0] - F
        u = ctrl.step(t, meas, ref)
        if queue:
            queue.append(u)
            u = queue.pop(0)
        if torque_limit_nm > 0:
            u = min(max(u, -torque_limit_nm), torque_limit_nm)
        tq[k] = u
        z1 = np.zeros(3)
        torso(t + T, sv, z1)
        lumped_step(disc.Phi, disc.Gu, disc.Gz, disc.Gs, x, u, zp[0], z1[0])
        if not np.isfinite(x).all() or abs(x[1]) > 1.0:
            break
    w0, w1 = scen.evaluation_window(params)
    sel = (t_all >= w0) & (t_all <= w1)
    ok = bool(np.isfinite(x).all() and abs(x[1]) <= 1.0)
    out: dict[str, Any] = {
        "max_force_error_n": float(np.max(np.abs(err[sel]))) if ok else float("inf"),
        "rms_force_error_n": float(np.sqrt(np.mean(err[sel] ** 2))) if ok else float("inf"),
        "peak_torque_nm": float(np.max(np.abs(tq[sel]))) if ok else float("inf"),
        "window_s": [w0, w1], "diverged": not ok,
    }
    if keep:
        out.update(t=t_all, force_error=err, torque=tq)
    return out
