"""Returns MuJoCo-plant parameters fitted to a logged run of the MuJoCo plant (``bws identify
--plant mujoco``): the plant of the log (mjcf/bws.xml patched from the parameters, with the
log's effects) rolled out open loop by :func:`mujoco.rollout.rollout` from the run's start,
under the logged torque (held over each row's period, over its physics substeps, as the
plant holds it) and torso height (linear between rows over the substeps), its rope force,
motor angle and speed compared with the log's; fitted by :func:`analysis.identify_fit.solve`
(the same weighting, refit and intervals as the lumped fit).

What a rollout of the MjModel holds: every effect MuJoCo computes itself (the screw, both
trolleys' masses, the rail and screw friction as MuJoCo's friction loss, the rope tendon
with its slack deadband, a torque limit applied to the logged torque). What it does not:
the effects the project applies in its compiled control callback between mj_step1 and
mj_step2 (the sectioned rope's tensions, so its pulleys and their bearing friction; the
rope damping; the compliant patient and the fall). A log of such a plant is refused (exit 2)
with the reason. Sensor effects (noise, quantization) are what the residual is; the
measurement delay shifts the model's measurements by one control period.
"""

from __future__ import annotations

import time
from typing import Any

import mujoco
import mujoco.rollout
import numpy as np

from analysis.identify_fit import FitResult, Problem, boxes, parse_channels, solve
from analysis.identify_log import IdentifyError, Log, read_log
from analysis.identify_model import FitParam, with_values
from bws_mj.errors import ParameterError
from bws_mj.params import ParamSet
from bws_mj.plants.mujoco.effects import EFFECTS
from bws_mj.plants.mujoco.plant import MujocoPlant

#: The parameters ``bws identify --plant mujoco --fit`` knows, by name.
MUJOCO_FIT_PARAMS: dict[str, FitParam] = {
    "k_l": FitParam("device", "rope_stiffness_n_per_m", "N/m", "rope stiffness (the tendon's)"),
    "k_s": FitParam("device", "spring_stiffness_n_per_m", "N/m", "spring stiffness"),
    "b_s": FitParam("device", "spring_damping_ns_per_m", "N s/m", "spring damping"),
    "I_Z": FitParam("device", "rotor_inertia_kgm2", "kg m^2", "reduced rotor inertia"),
    "b_Z": FitParam("device", "motor_damping_nms", "N m s/rad", "motor viscous friction"),
    "m_w": FitParam("device", "trolley2_mass_kg", "kg", "trolley-2 mass"),
    "m_1": FitParam("multibody", "trolley1_mass_kg", "kg", "trolley-1 mass"),
    "F_rail": FitParam("multibody", "rail_friction_n", "N",
                       "each rail's friction (MuJoCo friction loss; needs the log's --friction)",
                       True, 2.0),
    "tau_screw": FitParam("multibody", "screw_friction_nm", "N m",
                          "the screw's friction (MuJoCo friction loss; needs --friction)",
                          True, 0.02),
}

#: Effects of the log's plant a rollout of the MjModel cannot hold -> why.
UNSUPPORTED = {
    "rope_damping": "the rope damping is a force the compiled callback applies",
    "compliant": "the compliant patient's leg force is applied by the compiled callback",
    "fall": "the fall scales the compliant patient's leg force in the compiled callback",
}


def _plant_options(log: Log) -> dict[str, Any]:
    """Returns the MujocoPlant effects of the log's run (its metrics.json), or raises
    IdentifyError where the log is not of a MuJoCo plant a rollout can hold."""
    m = log.metrics
    if m.get("plant") != "mujoco" or not isinstance(m.get("plant_options"), dict):
        raise IdentifyError(
            f"--plant mujoco: the log {log.source!r} is not of a MuJoCo plant run (its "
            f"metrics give plant {m.get('plant')!r}); valid: the run directory (or run.mcap) of "
            "bws simulate --plant mujoco, or --plant lumped"
        )
    opts = {k: v for k, v in m["plant_options"].items() if k in EFFECTS}
    if opts.get("rope", "tendon") != "tendon":
        raise IdentifyError(
            "--plant mujoco: the log's plant has the sectioned rope, whose tensions (and so its "
            "pulleys and their bearing friction) the project's compiled callback applies "
            "between mj_step1 and mj_step2; a rollout of the MjModel (mujoco.rollout, "
            "mujoco.sysid's) does not run it; valid: a log of the tendon rope, or --plant "
            "lumped (which fits the rope the sectioned one acts as)"
        )
    bad = [f"{k} ({why})" for k, why in UNSUPPORTED.items() if opts.get(k)]
    if bad:
        raise IdentifyError(
            f"--plant mujoco: the log's plant has effect(s) a rollout of the MjModel cannot "
            f"hold: {'; '.join(bad)}; valid: a log without them, or --plant lumped"
        )
    return opts


class MujocoRollout:
    """Returns the rope force, motor angle and speed of the log's MuJoCo plant at the log's
    rows for a ParamSet (``__call__``), rolled out from the run's start."""

    def __init__(self, log: Log, opts: dict[str, Any], params: ParamSet):
        self.log, self.opts = log, opts
        self._plant = MujocoPlant
        c = log.columns
        self.u = np.asarray(c["torque_Nm"], float)
        if opts.get("torque_limit"):
            lim = params.multibody.servo_torque_limit_nm
            self.u = np.clip(self.u, -lim, lim)
        self.z = np.asarray(c["torso_z_m"], float)
        self.delay = bool(opts.get("measurement_delay"))
        self._data: Any = None
        self.rollouts = 0

    def __call__(self, params: ParamSet) -> np.ndarray:
        plant = self._plant(params, self.log.period_s, **self.opts)
        m = plant.model
        m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
        z, n = self.z, plant.substeps
        plant.reset(np.array([z[0], (z[1] - z[0]) / self.log.period_s, 0.0]))
        d = plant.data
        spec = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)
        x0 = np.empty(mujoco.mj_stateSize(m, spec))
        mujoco.mj_getState(m, d, x0, spec)
        rows = z.size
        frac = np.arange(n) / n
        z_next = np.append(z[1:], z[-1])
        zs = (z[:, None] + (z_next - z)[:, None] * frac[None, :]).ravel()  # each substep
        mid = m.body_mocapid[m.body("torso").id]
        mocap = np.tile(d.mocap_pos.ravel(), (rows * n, 1))
        mocap[:, 3 * mid + 2] = m.body_pos[m.body("torso").id, 2] + zs
        ctrl = np.zeros((rows * n, m.nu))
        ctrl[:, m.actuator("servo").id] = np.repeat(self.u, n)
        cspec = int(mujoco.mjtState.mjSTATE_CTRL) | int(mujoco.mjtState.mjSTATE_MOCAP_POS)
        control = np.hstack([ctrl, mocap])
        _, sens = mujoco.rollout.rollout(m, d, x0[None, :], control[None, :, :],
                                         control_spec=cspec)
        self.rollouts += 1
        s = sens[0, ::n]  # the sensors at the start of each row's first substep
        out = np.empty((3, rows))
        rope = m.tendon("rope").id
        stretch = s[:, m.sensor_adr[m.sensor("rope_length").id]] - m.tendon_lengthspring[rope, 1]
        out[0] = m.tendon_stiffness[rope] * stretch
        if plant.options.get("rope_slack", True):
            out[0] = np.maximum(out[0], 0.0)
        out[1] = s[:, m.sensor_adr[m.sensor("motor_angle").id]]
        out[2] = s[:, m.sensor_adr[m.sensor("motor_velocity").id]]
        if self.delay:  # the sensor's sample of one period earlier (the first row: its own)
            out[:, 1:] = out[:, :-1].copy()
        return out


def fit_mujoco(params: ParamSet, path: str, names: list[str],
               bounds: dict[str, tuple[float, float]] | None = None,
               channels_text: str | None = None, *, start_s: float = 0.0,
               end_s: float | None = None) -> tuple[FitResult, Log]:
    """Returns (the fit of ``names`` of the MuJoCo plant to the log at ``path``, the log's
    window start_s..end_s the residual is of). The rollout starts at the run's start (its
    reset state), whatever the window."""
    t0 = time.perf_counter()
    full = read_log(path)
    log = read_log(path, start_s=start_s, end_s=end_s)
    if full.t[0] > 1e-12:
        raise IdentifyError(
            f"--plant mujoco: the log {full.source!r} starts at t = {full.t[0]:g} s; the rollout "
            "starts at the run's reset state, t = 0; valid: the whole log of a run"
        )
    opts = _plant_options(full)
    opts["seed"] = int(full.metrics.get("plant_options", {}).get("seed", 0))
    channels = parse_channels(channels_text, log)
    start, scale, lo, hi = boxes(params, names, bounds, MUJOCO_FIT_PARAMS)
    rollout = MujocoRollout(full, opts, params)
    first = int(np.searchsorted(full.t, log.t[0] - 1e-12))
    rows = slice(first, first + log.t.size)
    which = [("force", "angle", "speed").index(c) for c in channels]

    def model(theta: np.ndarray) -> tuple[np.ndarray, ParamSet]:
        p = with_values(params, names, theta * scale, MUJOCO_FIT_PARAMS)
        try:
            return rollout(p)[which, rows], p
        except ParameterError:  # a value the plant refuses (m_1 r^2 >= I_Z): a large misfit
            return np.full((len(which), log.t.size), np.nan), p

    problem = Problem(names=names, start=start, scale=scale, lo=lo, hi=hi, model=model)
    result = solve(problem, params, log, channels, t0, MUJOCO_FIT_PARAMS)
    result.plant = "mujoco"
    result.rollouts = rollout.rollouts
    return result, log
