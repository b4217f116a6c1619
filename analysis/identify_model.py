"""The identification model: the paper's lumped plant, Eq. (1), with the terms ``[identify]``
adds (Coulomb friction on the rotor and on trolley 2, viscous friction on trolley 2, rope
damping, a measurement delay), simulated open loop from a log's first row under its torque
and torso height; and the parameters ``bws identify --fit`` knows."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numba
import numpy as np

from analysis.identify_log import Log
from bws_mj.params import ParamSet

#: The offsets of the initial state the fit estimates with the parameters (nuisance
#: parameters): the first row's force [N] and force rate [N/s] (through x_w and x_w'), motor
#: angle [rad] and speed [rad/s]. The first row's measurements carry the sensors' noise: an
#: initial state taken from them as they are starts a transient of the trolley-2 mode that
#: the noise model does not count (it put b_s's 95 % interval 3.6 sigma wide, see
#: docs/guide/identify.md); estimated, its uncertainty enters the covariance.
INITIAL_STATE = (("F0", "N"), ("F_dot0", "N/s"), ("phi0", "rad"), ("phi_dot0", "rad/s"))


@dataclass(frozen=True)
class FitParam:
    """One parameter ``--fit`` may name: its ParamSet field, unit, meaning, and whether 0 is a
    valid value (a friction or damping term) with the typical size its box scales with."""

    section: str
    field: str
    unit: str
    meaning: str
    may_be_zero: bool = False
    typical: float = 0.0


#: The parameters ``bws identify --fit`` knows, by name.
FIT_PARAMS: dict[str, FitParam] = {
    "k_l": FitParam("device", "rope_stiffness_n_per_m", "N/m", "rope stiffness"),
    "k_s": FitParam("device", "spring_stiffness_n_per_m", "N/m", "spring stiffness"),
    "b_s": FitParam("device", "spring_damping_ns_per_m", "N s/m", "spring damping"),
    "I_Z": FitParam("device", "rotor_inertia_kgm2", "kg m^2", "reduced rotor inertia"),
    "b_Z": FitParam("device", "motor_damping_nms", "N m s/rad", "motor viscous friction"),
    "m_w": FitParam("device", "trolley2_mass_kg", "kg", "trolley-2 mass"),
    "tau_c": FitParam("identify", "motor_coulomb_nm", "N m", "rotor Coulomb friction", True, 0.02),
    "F_c": FitParam("identify", "trolley_coulomb_n", "N", "trolley-2 Coulomb friction", True, 2.0),
    "b_w": FitParam("identify", "trolley_viscous_ns_per_m", "N s/m", "trolley-2 viscous friction",
                    True, 10.0),
    "b_l": FitParam("identify", "rope_damping_ns_per_m", "N s/m", "rope damping", True, 100.0),
    "delay": FitParam("identify", "measurement_delay_s", "s", "measurement delay", True, 2e-4),
}


def _values(params: ParamSet, names: list[str],
            table: dict[str, FitParam] | None = None) -> np.ndarray:
    table = FIT_PARAMS if table is None else table
    return np.array([getattr(getattr(params, table[n].section), table[n].field)
                     for n in names], float)


def with_values(params: ParamSet, names: list[str], values: np.ndarray,
                table: dict[str, FitParam] | None = None) -> ParamSet:
    """Returns ``params`` with the named fit parameters set to ``values`` (no design reset:
    the values are a model of the device, not new gains)."""
    table = FIT_PARAMS if table is None else table
    by_section: dict[str, dict[str, float]] = {}
    for n, v in zip(names, values):
        fp = table[n]
        by_section.setdefault(fp.section, {})[fp.field] = float(v)
    new = {s: dataclasses.replace(getattr(params, s), **kv) for s, kv in by_section.items()}
    return dataclasses.replace(params, **new)


def discretize(params: ParamSet, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Returns (Phi (4, 4), G (4, 5)) of x[k+1] = Phi x[k] + G [u, f_motor, f_trolley, z0, dz]
    over one period: torque u and the friction torque / force held, the torso linear from z0
    to z0 + dz; x = [phi, x_w, phi', x_w'] (the lumped plant's Discretization with rope
    damping and the friction inputs)."""
    dev, idf = params.device, params.identify
    r = dev.r_m_per_rad
    bs, ks = dev.spring_damping_ns_per_m, dev.spring_stiffness_n_per_m
    kl = dev.rope_stiffness_n_per_m
    bl = idf.rope_damping_ns_per_m
    bw = idf.trolley_viscous_ns_per_m
    iz, mw = dev.rotor_inertia_kgm2, dev.trolley2_mass_kg
    M_inv = np.diag([1.0 / iz, 1.0 / mw])
    B = np.array([[dev.motor_damping_nms + bs * r * r, -bs * r], [-bs * r, bs + 4.0 * bl + bw]])
    K = np.array([[ks * r * r, -ks * r], [-ks * r, ks + 4.0 * kl]])
    n = 4
    big = np.zeros((n + 5, n + 5))
    big[0:2, 2:4] = np.eye(2)
    big[2:4, 0:2] = -M_inv @ K
    big[2:4, 2:4] = -M_inv @ B
    big[2, n] = big[2, n + 1] = 1.0 / iz  # u and the rotor's friction torque
    big[3, n + 2] = 1.0 / mw  # trolley 2's friction force
    big[3, n + 3] = 2.0 * kl / mw  # the torso's z through the rope
    big[3, n + 4] = 2.0 * bl / (mw * period_s)  # ... and z' = dz / T through its damping
    big[n + 3, n + 4] = 1.0 / period_s  # z(t) = z0 + dz t / T
    E = expm_small(big * period_s)
    return E[:n, :n].copy(), E[:n, n:].copy()


def expm_small(a: np.ndarray) -> np.ndarray:
    """Returns exp(a) of a small square matrix: scaling and squaring with an order-16 Taylor
    series (the scaled norm <= 1/2: truncation below 1e-19 relative). scipy.linalg.expm gives
    the same to rounding (tests/test_identify.py) at 30x the cost on 9 x 9, which was the
    fit's bottleneck (one per model evaluation)."""
    norm = float(np.max(np.sum(np.abs(a), axis=1)))
    s = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    x = a / (2.0 ** s)
    term = np.eye(a.shape[0])
    out = term.copy()
    for k in range(1, 17):
        term = term @ x / k
        out = out + term
    for _ in range(s):
        out = out @ out
    return out


@numba.njit(cache=True)
def _simulate(Phi, G, x0, u, z, kl, bl, tau_c, v_rot, f_c, v_tr, period, out):  # pragma: no cover
    """Writes the force, motor angle and motor speed of each row into out (3, N)."""
    n = u.size
    x = x0.copy()
    xn = np.empty(4)
    for k in range(n):
        dzk = (z[k + 1] - z[k]) if k + 1 < n else (z[k] - z[k - 1])
        out[0, k] = kl * (2.0 * x[1] - z[k]) + bl * (2.0 * x[3] - dzk / period)
        out[1, k] = x[0]
        out[2, k] = x[2]
        fm = -tau_c * math.tanh(x[2] / v_rot)
        ft = -f_c * math.tanh(x[3] / v_tr)
        for i in range(4):
            xn[i] = (Phi[i, 0] * x[0] + Phi[i, 1] * x[1] + Phi[i, 2] * x[2] + Phi[i, 3] * x[3]
                     + G[i, 0] * u[k] + G[i, 1] * fm + G[i, 2] * ft + G[i, 3] * z[k]
                     + G[i, 4] * dzk)
        for i in range(4):
            x[i] = xn[i]
        if not (abs(x[0]) < 1e12 and abs(x[1]) < 1e12):
            for j in range(k + 1, n):
                out[0, j] = np.nan
                out[1, j] = np.nan
                out[2, j] = np.nan
            return


def simulate(params: ParamSet, log: Log, x0_offset: np.ndarray | None = None) -> np.ndarray:
    """Returns the model's [force N, motor angle rad, motor speed rad/s] at the log's rows,
    shape (3, N), from the log's first row (its force, force rate, motor angle and speed
    plus ``x0_offset``, in the units of :data:`INITIAL_STATE`), driven by its torque and
    torso height."""
    c = log.columns
    dev, idf = params.device, params.identify
    Phi, G = discretize(params, log.period_s)
    kl = dev.rope_stiffness_n_per_m
    z = c["torso_z_m"]
    dz0 = (z[1] - z[0]) / log.period_s
    f0 = c["force_measured_N"][0]
    fd0 = c["force_rate_N_per_s"][0] if "force_rate_N_per_s" in c else (
        (c["force_measured_N"][1] - f0) / log.period_s)
    off = np.zeros(4) if x0_offset is None else x0_offset
    f0, fd0 = f0 + off[0], fd0 + off[1]
    bl = idf.rope_damping_ns_per_m
    # F = k_l (2 x_w - z) + b_l (2 x_w' - z'): x_w from F where the rope is a spring.
    xw0 = ((f0 - bl * (fd0 / kl)) / kl + z[0]) / 2.0 if bl > 0 else (f0 / kl + z[0]) / 2.0
    x0 = np.array([
        (c["motor_angle_rad"][0] if "motor_angle_rad" in c else 0.0) + off[2],
        xw0,
        (c["motor_velocity_rad_per_s"][0] if "motor_velocity_rad_per_s" in c else 0.0) + off[3],
        (fd0 / kl + dz0) / 2.0,
    ])
    out = np.empty((3, z.size))
    _simulate(Phi, G, x0, np.ascontiguousarray(c["torque_Nm"]), np.ascontiguousarray(z),
              kl, bl, idf.motor_coulomb_nm, idf.friction_speed_rad_per_s,
              idf.trolley_coulomb_n, idf.friction_speed_m_per_s, log.period_s, out)
    d = idf.measurement_delay_s
    if d > 0.0:  # the sensor's sample of d earlier, linear between rows (the first before)
        for i in range(3):
            out[i] = np.interp(log.t - d, log.t, out[i])
    return out

