"""Returns the MuJoCo multibody plant of the BWS device behind the loop's plant interface.

:class:`MujocoPlant` offers ``reset``, ``measure``, ``advance`` and ``extras`` like the
lumped plant (see :class:`bws_mj.loop.Plant`), and a compiled fast path
:meth:`MujocoPlant.run_chunk` with the semantics of :func:`bws_mj.loop.run_plant_chunk`:
a numba ``@cfunc`` installed with :func:`mujoco.set_mjcb_control` runs the measurement,
:func:`controllers.kernel.control_step` and :func:`bws_mj.loop.bookkeep` inside
``mj_step(m, d, nstep=N)``, so the controller costs no Python per step (MUJOCO_NOTES
section 5). Both paths call the same compiled measurement and force functions, and give
the same run (tests/test_mujoco_plant.py).

Timing within one control period k (t = k T, T = n h with n physics substeps of h):
the measurement is taken at the state of t (the callback runs after MuJoCo's position and
velocity stages); the torque is held for T; the kinematic torso is moved linearly from
z_p(t) to z_p(t + T) over the substeps (the lumped plant's first-order hold).

Rope force (no MuJoCo sensor gives a tendon's passive force):
F = k_l max(L - L0, 0) (+ b_l L' while taut with the rope-damping effect), where L is the
rope tendon length; F' = k_l (L' + dL/dz z_p') while taut (the kinematic torso is a mocap
body, whose velocity MuJoCo does not see; dL/dz = -1 is measured at build time).

Effects (issue 4 section 5); each is a keyword of :class:`MujocoPlant` and a switch of
``bws simulate`` (:func:`add_effect_args`). Magnitudes come from ``[multibody]``.
Default: the lumped model's assumptions hold.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
from typing import Any

import mujoco
import numba
import numpy as np
from numba import types
from numba.extending import intrinsic

from bws_mj import mjcf_build
from bws_mj.errors import ScenarioError
from bws_mj.loop import bookkeep
from bws_mj.mjcf_build import LEG_ACTUATOR, ROPE_DAMPER_ACTUATOR, TORSO_JOINT, ModelOptions
from bws_mj.params import ParamSet
from bws_mj.scenarios import SV_MASK_Z, reference, torso
from controllers import kernel

#: Effect keywords of MujocoPlant -> (default, CLI flag, help).
EFFECTS: dict[str, tuple[Any, str, str]] = {
    "screw": ("equality", "--screw",
              "ball-screw model: equality (rotor DOF, default) or gear (rotor folded into "
              "trolley 1; same dynamics, faster)"),
    "trolley1_mass": (False, "--trolley1-mass",
                      "trolley 1 carries multibody.trolley1_mass_kg on top of I_Z "
                      "(the lumped I_Z then misses m_1 r^2)"),
    "friction": (False, "--friction",
                 "Coulomb friction: multibody.screw_friction_nm on the screw, "
                 "multibody.rail_friction_n on each rail"),
    "rope_slack": (True, "--no-rope-slack",
                   "make the rope a two-sided spring (pushes when slack, as the lumped model)"),
    "rope_damping": (False, "--rope-damping",
                     "rope damping multibody.rope_damping_ns_per_m, only while taut"),
    "torque_limit": (False, "--torque-limit",
                     "clip the servo torque at +-multibody.servo_torque_limit_nm"),
    "force_noise": (False, "--force-noise",
                    "Gaussian force-sensor noise of multibody.force_noise_std_n (seeded by --seed)"),
    "force_quantization": (False, "--force-quantization",
                           "round the measured force to multibody.force_quantum_n"),
    "measurement_delay": (False, "--measurement-delay",
                          "the controller sees the measurement of the previous control period"),
    "fall": (False, "--fall",
             "the patient's legs give way at multibody.fall_at_s over multibody.fall_duration_s "
             "(implies --compliant-patient)"),
    "compliant": (False, "--compliant-patient",
                  "torso with body mass on legs (multibody.torso_mass_kg, leg_stiffness, "
                  "leg_damping) tracking the gait, so the rope acts back on the patient"),
}

# ---- plant configuration (pcfg) and state (pstate) slots -------------------------------
(P_KL, P_L0, P_BL, P_SLACK, P_CZ, P_TLIM, P_NOISE, P_QUANT, P_DELAY, P_SEED, P_NSUB,
 P_COMPLIANT, P_MT, P_KLEG, P_BLEG, P_FNOM, P_G, P_R, P_ZNOM, P_GEAR,
 I_QMOTOR, I_VMOTOR, I_QX1, I_QXW, I_QTORSO, I_VTORSO, I_MOCAPZ, I_ROPE,
 I_ACT_SERVO, I_ACT_DAMP, I_ACT_LEG, P_FALL_T, P_FALL_DUR, P_FALL_FRAC) = range(34)
PCFG_SIZE = 34

(S_K, S_J, S_Z0, S_Z1, S_ZD, S_ZDD, S_U, S_DIV, S_KDIV, S_K1, S_HAVEPREV) = range(11)
S_PREV = 11  # previous measurement (4) for the one-sample delay
S_ZP = 15  # torso motion z_p, z_p', z_p'' at t = k T (3), computed when period k - 1 ended
PST_SIZE = 18

# ---- run parameters (float array shared with the callback) -----------------------------
R_DT, R_WIN0, R_WIN1, R_LOG_EVERY = range(4)
RUN_SIZE = 4


@numba.njit(cache=True)
def _splitmix64(x):  # pragma: no cover - compiled
    x = x + np.uint64(0x9E3779B97F4A7C15)
    z = x
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@numba.njit(cache=True)
def gauss(seed, k):  # pragma: no cover - compiled
    """Returns a standard normal number fixed by (seed, k): counter-based, so any path or
    chunking of a run draws the same noise (Box-Muller on two splitmix64 draws)."""
    s = _splitmix64(np.uint64(seed) * np.uint64(0xD1B54A32D192ED03) + np.uint64(k))
    s2 = _splitmix64(s)
    u1 = (float(s >> np.uint64(11)) + 1.0) * (1.0 / 9007199254740992.0)
    u2 = float(s2 >> np.uint64(11)) * (1.0 / 9007199254740992.0)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@numba.njit(cache=True)
def rope_tension(pcfg, length_m, rate_m_per_s):  # pragma: no cover - compiled
    """Returns (F [N], F' [N/s]) of the rope of length L and rate L' (taut only if slack)."""
    stretch = length_m - pcfg[P_L0]
    if pcfg[P_SLACK] != 0.0 and stretch <= 0.0:
        return 0.0, 0.0
    f = pcfg[P_KL] * stretch + pcfg[P_BL] * rate_m_per_s
    if pcfg[P_SLACK] != 0.0 and f < 0.0:
        f = 0.0
    return f, pcfg[P_KL] * rate_m_per_s


@numba.njit(cache=True)
def plant_measure(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zp, k, out):  # pragma: no cover
    """Writes [theta_a rad, theta_a' rad/s, F N, F' N/s] as the controller sees them into out.

    Applies the force-sensor noise, quantization and the one-sample delay when enabled.
    """
    iq = int(pcfg[I_QMOTOR])
    iv = int(pcfg[I_VMOTOR])
    if pcfg[P_GEAR] != 0.0:
        th = qpos[iq] / pcfg[P_R]
        dth = qvel[iv] / pcfg[P_R]
    else:
        th = qpos[iq]
        dth = qvel[iv]
    ir = int(pcfg[I_ROPE])
    f, df = rope_tension(pcfg, ten_length[ir], ten_velocity[ir] + pcfg[P_CZ] * zp[1])
    if pcfg[P_NOISE] > 0.0:
        f += pcfg[P_NOISE] * gauss(int(pcfg[P_SEED]), k)
    if pcfg[P_QUANT] > 0.0:
        f = pcfg[P_QUANT] * math.floor(f / pcfg[P_QUANT] + 0.5)
    if pcfg[P_DELAY] != 0.0:
        if pstate[S_HAVEPREV] != 0.0:
            out[0] = pstate[S_PREV]
            out[1] = pstate[S_PREV + 1]
            out[2] = pstate[S_PREV + 2]
            out[3] = pstate[S_PREV + 3]
        else:
            out[0] = th
            out[1] = dth
            out[2] = f
            out[3] = df
        pstate[S_PREV] = th
        pstate[S_PREV + 1] = dth
        pstate[S_PREV + 2] = f
        pstate[S_PREV + 3] = df
        pstate[S_HAVEPREV] = 1.0
    else:
        out[0] = th
        out[1] = dth
        out[2] = f
        out[3] = df


@numba.njit(cache=True)
def plant_forces(pcfg, qpos, qvel, ten_length, ten_velocity, ctrl, u, zc, zd, zdd, t):  # pragma: no cover
    """Writes the actuator inputs of one physics step (at time t [s]) into ctrl.

    Servo torque u [N m] (clipped with the torque limit); the rope damping force (only
    while taut, and never making the rope push); the compliant patient's leg force
    m (g + z_p'') - F_nom + k_leg (z_p - z) + b_leg (z_p' - z') [N], scaled down from 1 to
    the fall fraction over the fall duration once a fall has started.
    """
    tl = pcfg[P_TLIM]
    if u > tl:
        u = tl
    elif u < -tl:
        u = -tl
    ctrl[int(pcfg[I_ACT_SERVO])] = u
    ia = int(pcfg[I_ACT_DAMP])
    if ia >= 0:
        ir = int(pcfg[I_ROPE])
        stretch = ten_length[ir] - pcfg[P_L0]
        rate = ten_velocity[ir] + pcfg[P_CZ] * zd
        damp = 0.0
        if pcfg[P_SLACK] == 0.0 or stretch > 0.0:
            damp = pcfg[P_BL] * rate
            elastic = pcfg[P_KL] * stretch
            if pcfg[P_SLACK] != 0.0 and elastic + damp < 0.0:
                damp = -elastic
        ctrl[ia] = -damp  # a tendon motor's positive force lengthens the tendon
    il = int(pcfg[I_ACT_LEG])
    if il >= 0:
        z = qpos[int(pcfg[I_QTORSO])]
        v = qvel[int(pcfg[I_VTORSO])]
        leg = (
            pcfg[P_MT] * (pcfg[P_G] + zdd) - pcfg[P_FNOM]
            + pcfg[P_KLEG] * (zc - z) + pcfg[P_BLEG] * (zd - v)
        )
        tf = pcfg[P_FALL_T]
        if tf >= 0.0 and t > tf:
            gone = (t - tf) / pcfg[P_FALL_DUR]
            if gone > 1.0:
                gone = 1.0
            leg *= 1.0 - gone * (1.0 - pcfg[P_FALL_FRAC])
        ctrl[il] = leg


@numba.njit(cache=True)
def plant_extras(pcfg, qpos, mocap_pos, ten_length, ten_velocity, zp, extra):  # pragma: no cover
    """Writes [torso_z_m, trolley1_x_m, trolley2_x_m, true rope force N] into extra.

    The true force is what the rope carries, before any sensor noise, quantization or delay.
    """
    if pcfg[P_COMPLIANT] != 0.0:
        extra[0] = qpos[int(pcfg[I_QTORSO])]
    else:
        extra[0] = mocap_pos[int(pcfg[I_MOCAPZ])] - pcfg[P_ZNOM]
    extra[1] = qpos[int(pcfg[I_QX1])]
    extra[2] = qpos[int(pcfg[I_QXW])]
    ir = int(pcfg[I_ROPE])
    f, _ = rope_tension(pcfg, ten_length[ir], ten_velocity[ir] + pcfg[P_CZ] * zp[1])
    extra[3] = f


#: Scratch floats of the callback (no allocation per step): zp, ref, meas, m4, extra, zp1.
SCRATCH_SIZE = 24


@numba.njit(cache=True)
def callback_body(cfg, cstate, cout, sv, log, acc, pcfg, pstate, run, scratch,
                  qpos, qvel, ctrl, ten_length, ten_velocity, mocap_pos):  # pragma: no cover
    """Runs one physics step's share of the closed loop (called from the MuJoCo callback).

    At the first substep of period k it does what one iteration of
    :func:`bws_mj.loop.run_plant_chunk` does before ``plant.advance``; at every substep it
    writes the actuator inputs and moves the kinematic torso for the next physics step.
    """
    if pstate[S_DIV] != 0.0 or pstate[S_K] >= pstate[S_K1]:
        return
    nsub = int(pcfg[P_NSUB])
    j = int(pstate[S_J])
    dt = run[R_DT]
    k = int(pstate[S_K])
    zp = scratch[0:3]
    if j == 0:
        t = k * dt
        ref = scratch[3:6]
        meas = scratch[6:13]
        m4 = scratch[13:17]
        extra = scratch[17:21]
        zp1 = scratch[21:24]
        zp[0] = pstate[S_ZP]  # = torso(k * dt), as the loop evaluates it
        zp[1] = pstate[S_ZP + 1]
        zp[2] = pstate[S_ZP + 2]
        reference(t, sv, ref)
        plant_measure(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zp, k, m4)
        meas[0] = m4[0]
        meas[1] = m4[1]
        meas[2] = m4[2]
        meas[3] = m4[3]
        meas[4] = sv[SV_MASK_Z] * zp[0]
        meas[5] = sv[SV_MASK_Z + 1] * zp[1]
        meas[6] = sv[SV_MASK_Z + 2] * zp[2]
        u = kernel.control_step(cfg, cstate, meas, ref, cout)
        plant_extras(pcfg, qpos, mocap_pos, ten_length, ten_velocity, zp, extra)
        if bookkeep(k, t, meas, ref, zp, extra, cout, cstate, log, int(run[R_LOG_EVERY]),
                    acc, run[R_WIN0], run[R_WIN1]):
            pstate[S_DIV] = 1.0
            pstate[S_KDIV] = k
            return
        torso(t + dt, sv, zp1)
        pstate[S_Z0] = zp[0]
        pstate[S_Z1] = zp1[0]
        pstate[S_ZD] = zp[1]
        pstate[S_ZDD] = zp[2]
        pstate[S_U] = u
    z0 = pstate[S_Z0]
    z1 = pstate[S_Z1]
    zc = z0 + (z1 - z0) * j / nsub
    plant_forces(pcfg, qpos, qvel, ten_length, ten_velocity, ctrl, pstate[S_U], zc,
                 pstate[S_ZD], pstate[S_ZDD], (k + j / nsub) * dt)
    j += 1
    if j == nsub:
        j = 0
        k += 1
        torso(k * dt, sv, zp)
        znext = zp[0]
        pstate[S_ZP] = zp[0]
        pstate[S_ZP + 1] = zp[1]
        pstate[S_ZP + 2] = zp[2]
        pstate[S_K] = k
    else:
        znext = z0 + (z1 - z0) * j / nsub
    pstate[S_J] = j
    if pcfg[P_COMPLIANT] == 0.0:
        mocap_pos[int(pcfg[I_MOCAPZ])] = pcfg[P_ZNOM] + znext


# ---- the compiled MuJoCo callback --------------------------------------------------------
@intrinsic
def _f64_ptr(typingctx, addr):  # pragma: no cover - compiled
    if not isinstance(addr, types.Integer):
        return None
    sig = types.CPointer(types.float64)(addr)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(types.CPointer(types.float64)))

    return sig, codegen


@intrinsic
def _i64_ptr(typingctx, addr):  # pragma: no cover - compiled
    if not isinstance(addr, types.Integer):
        return None
    sig = types.CPointer(types.int64)(addr)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(types.CPointer(types.int64)))

    return sig, codegen


# Context: (address, length) of each array the callback reaches; the log has rows, cols.
(X_CFG, X_CST, X_COUT, X_SV, X_LOG, X_ACC, X_PCFG, X_PST, X_RUN, X_SCR,
 X_QPOS, X_QVEL, X_CTRL, X_TL, X_TV, X_MOCAP) = range(0, 48, 3)
CTX_SIZE = 48
#: Lives for the whole process: its address is compiled into the callback.
_CTX = np.zeros(CTX_SIZE, dtype=np.int64)
_CTX_ADDR = int(_CTX.ctypes.data)
_CALLBACK: Any = None
_ACTIVE = threading.Lock()


def _compiled_callback() -> Any:
    """Returns the ctypes pointer of the control callback (compiled on first use, ~1 s)."""
    global _CALLBACK
    if _CALLBACK is not None:
        return _CALLBACK
    ctx_addr = _CTX_ADDR

    @numba.cfunc(types.void(types.voidptr, types.voidptr), nopython=True)
    def _cb(m, d):  # pragma: no cover - compiled
        c = numba.carray(_i64_ptr(ctx_addr), (CTX_SIZE,))
        cfg = numba.carray(_f64_ptr(c[X_CFG]), (c[X_CFG + 1],))
        cst = numba.carray(_f64_ptr(c[X_CST]), (c[X_CST + 1],))
        cout = numba.carray(_f64_ptr(c[X_COUT]), (c[X_COUT + 1],))
        sv = numba.carray(_f64_ptr(c[X_SV]), (c[X_SV + 1],))
        log = numba.carray(_f64_ptr(c[X_LOG]), (c[X_LOG + 1], c[X_LOG + 2]))
        acc = numba.carray(_f64_ptr(c[X_ACC]), (c[X_ACC + 1],))
        pcfg = numba.carray(_f64_ptr(c[X_PCFG]), (c[X_PCFG + 1],))
        pst = numba.carray(_f64_ptr(c[X_PST]), (c[X_PST + 1],))
        run = numba.carray(_f64_ptr(c[X_RUN]), (c[X_RUN + 1],))
        scr = numba.carray(_f64_ptr(c[X_SCR]), (c[X_SCR + 1],))
        qpos = numba.carray(_f64_ptr(c[X_QPOS]), (c[X_QPOS + 1],))
        qvel = numba.carray(_f64_ptr(c[X_QVEL]), (c[X_QVEL + 1],))
        ctrl = numba.carray(_f64_ptr(c[X_CTRL]), (c[X_CTRL + 1],))
        tl = numba.carray(_f64_ptr(c[X_TL]), (c[X_TL + 1],))
        tv = numba.carray(_f64_ptr(c[X_TV]), (c[X_TV + 1],))
        mocap = numba.carray(_f64_ptr(c[X_MOCAP]), (c[X_MOCAP + 1],))
        callback_body(cfg, cst, cout, sv, log, acc, pcfg, pst, run, scr, qpos, qvel, ctrl, tl, tv,
                      mocap)

    _CALLBACK = _cb
    return _cb


def _put(slot: int, arr: np.ndarray) -> None:
    if arr.dtype != np.float64 or not arr.flags.c_contiguous:
        raise TypeError(f"callback array in slot {slot} must be C-contiguous float64")
    _CTX[slot] = arr.ctypes.data
    if arr.ndim == 2:
        _CTX[slot + 1], _CTX[slot + 2] = arr.shape
    else:
        _CTX[slot + 1] = arr.size


# ---- the plant ---------------------------------------------------------------------------
def _options_from(effects: dict[str, Any]) -> tuple[ModelOptions, dict[str, Any]]:
    unknown = sorted(set(effects) - set(EFFECTS))
    if unknown:
        raise ScenarioError(
            f"unknown MuJoCo plant option(s) {', '.join(unknown)}; valid: {', '.join(EFFECTS)}, "
            "seed, substeps"
        )
    eff = {name: effects.get(name, default) for name, (default, _, _) in EFFECTS.items()}
    if eff["fall"] is True:
        eff["compliant"] = True  # a fall needs a patient with a body the rope can catch
    for name, value in eff.items():
        if name != "screw" and not isinstance(value, (bool, np.bool_)):
            raise ScenarioError(f"MuJoCo plant option {name} must be true or false, got {value!r}")
    opts = ModelOptions(
        screw=eff["screw"], trolley1_mass=bool(eff["trolley1_mass"]), friction=bool(eff["friction"]),
        rope_slack=bool(eff["rope_slack"]), rope_damping=bool(eff["rope_damping"]),
        compliant=bool(eff["compliant"]), visual=False,
    )
    return opts, eff


def substeps_for(params: ParamSet, period_s: float, substeps: int | None = None) -> int:
    """Returns the whole number of physics steps per control period (refuses any other)."""
    if substeps is not None:
        if not isinstance(substeps, (int, np.integer)) or isinstance(substeps, bool) or substeps < 1:
            raise ScenarioError(f"substeps must be a whole number >= 1, got {substeps!r}")
        return int(substeps)
    h = params.multibody.timestep_s
    if h == 0.0:  # automatic: the fewest substeps with a step <= max_timestep_s
        return max(1, math.ceil(period_s / params.multibody.max_timestep_s * (1.0 - 1e-12)))
    n = period_s / h
    if n < 0.999999 or abs(n - round(n)) > 1e-6 * max(1.0, n):
        raise ScenarioError(
            f"the control period {period_s:.9g} s is not a whole number of physics steps of "
            f"multibody.timestep_s = {h:.9g} s (ratio {n:.6g}); valid: timestep_s = period / n "
            f"for a whole n >= 1, e.g. {period_s / max(1, math.ceil(n)):.9g} s, or 0 for one step"
        )
    return int(round(n))


def _mujoco_warning(message: str) -> None:
    print(f"MuJoCo warning: {message.strip()}", file=sys.stderr)


def _route_mujoco_warnings() -> None:
    """Sends MuJoCo's warnings to stderr (by default it also writes MUJOCO_LOG.TXT into the
    working directory, outside --out)."""
    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(_mujoco_warning)


class MujocoPlant:
    """Returns the MuJoCo plant: the device of mjcf/bws.xml patched from ``params``.

    ``period_s`` is the control period [s]; the physics step is period_s / substeps
    (``substeps``, else ``multibody.timestep_s``, else the fewest substeps with a step <=
    ``multibody.max_timestep_s``: one step per period at 500 kHz, 10 at 2 kHz). ``seed``
    fixes the sensor noise. Effect keywords: see :data:`EFFECTS`.
    Attributes: ``model`` (MjModel), ``data`` (MjData), ``options`` (the effects used).
    """

    name = "mujoco"

    def __init__(self, params: ParamSet, period_s: float, *, seed: int = 0,
                 substeps: int | None = None, **effects: Any):
        if not (isinstance(period_s, (int, float)) and math.isfinite(period_s) and period_s > 0):
            raise ScenarioError(f"control period must be a finite number of seconds > 0, got {period_s!r}")
        if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
            raise ScenarioError(f"seed must be an integer >= 0, got {seed!r}")
        self.params = params
        self.period_s = float(period_s)
        self.seed = int(seed)
        self.model_options, eff = _options_from(effects)
        self.options = {**eff, "seed": self.seed}
        self.substeps = substeps_for(params, self.period_s, substeps)
        self.timestep_s = self.period_s / self.substeps
        _route_mujoco_warnings()
        self.model = mjcf_build.build_model(params, options=self.model_options)
        m = self.model
        m.opt.timestep = self.timestep_s
        # The plant reads d.ten_length and d.qpos directly; sensors would only cost time.
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
        # A diverging run must stay diverged (the loop detects it), not be reset to qpos0.
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
        # One equality row: island discovery costs ~10 % of a step and splits nothing.
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_ISLAND)
        self.data = mujoco.MjData(m)
        self.pcfg = self._make_pcfg(eff)
        self.pstate = np.zeros(PST_SIZE)
        self._run = np.zeros(RUN_SIZE)
        self._scratch = np.zeros(SCRATCH_SIZE)
        self._zp = np.zeros(3)
        self._k = 0
        self._measured = False
        self.reset(np.zeros(3))

    # -- configuration ------------------------------------------------------------------
    def _make_pcfg(self, eff: dict[str, Any]) -> np.ndarray:
        m, p = self.model, self.params
        dev, mb = p.device, p.multibody
        pc = np.zeros(PCFG_SIZE)
        rope = m.tendon("rope").id
        pc[P_KL] = m.tendon_stiffness[rope]
        pc[P_L0] = m.tendon_lengthspring[rope, 1]
        pc[P_BL] = mb.rope_damping_ns_per_m if eff["rope_damping"] else 0.0
        pc[P_SLACK] = 1.0 if eff["rope_slack"] else 0.0
        pc[P_TLIM] = mb.servo_torque_limit_nm if eff["torque_limit"] else np.inf
        pc[P_NOISE] = mb.force_noise_std_n if eff["force_noise"] else 0.0
        pc[P_QUANT] = mb.force_quantum_n if eff["force_quantization"] else 0.0
        pc[P_DELAY] = 1.0 if eff["measurement_delay"] else 0.0
        pc[P_SEED] = float(self.seed)
        pc[P_NSUB] = float(self.substeps)
        pc[P_COMPLIANT] = 1.0 if eff["compliant"] else 0.0
        pc[P_FALL_T] = mb.fall_at_s if eff["fall"] else -1.0
        pc[P_FALL_DUR] = mb.fall_duration_s
        pc[P_FALL_FRAC] = mb.fall_leg_force_fraction
        pc[P_MT] = mb.torso_mass_kg
        pc[P_KLEG] = mb.leg_stiffness_n_per_m
        pc[P_BLEG] = mb.leg_damping_ns_per_m
        pc[P_FNOM] = p.reference.constant_force_n
        pc[P_G] = -float(m.opt.gravity[2])
        pc[P_R] = dev.r_m_per_rad
        gear = self.model_options.screw == "gear"
        pc[P_GEAR] = 1.0 if gear else 0.0
        jm = m.joint("x1" if gear else "motor").id
        pc[I_QMOTOR] = m.jnt_qposadr[jm]
        pc[I_VMOTOR] = m.jnt_dofadr[jm]
        pc[I_QX1] = m.jnt_qposadr[m.joint("x1").id]
        pc[I_QXW] = m.jnt_qposadr[m.joint("xw").id]
        pc[I_ROPE] = rope
        pc[I_ACT_SERVO] = m.actuator("servo").id
        pc[I_ACT_DAMP] = m.actuator(ROPE_DAMPER_ACTUATOR).id if eff["rope_damping"] else -1
        pc[I_ACT_LEG] = -1
        body = m.body("torso")
        if eff["compliant"]:
            jt = m.joint(TORSO_JOINT).id
            pc[I_QTORSO] = m.jnt_qposadr[jt]
            pc[I_VTORSO] = m.jnt_dofadr[jt]
            pc[I_ACT_LEG] = m.actuator(LEG_ACTUATOR).id
            pc[P_CZ] = 0.0
            pc[P_ZNOM] = m.body_pos[body.id, 2]
        else:
            mid = m.body_mocapid[body.id]
            pc[I_MOCAPZ] = 3 * mid + 2
            pc[P_ZNOM] = m.body_pos[body.id, 2]
            pc[P_CZ] = self._rope_dl_dz()
        return pc

    def _rope_dl_dz(self) -> float:
        """Returns dL/dz of the harness [m/m] by a central difference (-1 for this layout)."""
        m, d = self.model, mujoco.MjData(self.model)
        mid = m.body_mocapid[m.body("torso").id]
        rope = m.tendon("rope").id
        dz = 1e-4
        lengths = []
        for s in (1.0, -1.0):
            d.mocap_pos[mid, 2] = m.body_pos[m.body("torso").id, 2] + s * dz
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_tendon(m, d)
            lengths.append(d.ten_length[rope])
        return float((lengths[0] - lengths[1]) / (2 * dz))

    # -- plant protocol ------------------------------------------------------------------
    def reset(self, zp0: np.ndarray) -> None:
        """Sets phi = 0, motor at rest, rope just taut (F = F' = 0) for torso motion zp0 (3,)."""
        m, d, pc = self.model, self.data, self.pcfg
        mujoco.mj_resetData(m, d)
        z0, zd0 = float(zp0[0]), float(zp0[1])
        d.qpos[int(pc[I_QXW])] = z0 / 2.0
        d.qvel[m.jnt_dofadr[m.joint("xw").id]] = zd0 / 2.0
        if pc[P_COMPLIANT] != 0.0:
            d.qpos[int(pc[I_QTORSO])] = z0
            d.qvel[int(pc[I_VTORSO])] = zd0
        else:
            d.mocap_pos.reshape(-1)[int(pc[I_MOCAPZ])] = pc[P_ZNOM] + z0
        self.pstate[:] = 0.0
        self._zp = np.asarray(zp0, float).copy()
        self._k = 0
        self._measured = False

    def measure(self, zp: np.ndarray) -> np.ndarray:
        """Returns [theta_a, theta_a', theta_p, theta_p'] (rad, rad/s, N, N/s) at the torso motion zp."""
        m, d, pc = self.model, self.data, self.pcfg
        self._zp = np.asarray(zp, float).copy()
        if pc[P_COMPLIANT] == 0.0:
            d.mocap_pos.reshape(-1)[int(pc[I_MOCAPZ])] = pc[P_ZNOM] + self._zp[0]
        mujoco.mj_step1(m, d)
        out = np.zeros(4)
        plant_measure(pc, self.pstate, d.qpos, d.qvel, d.ten_length, d.ten_velocity,
                      self._zp, self._k, out)
        self._measured = True
        return out

    def advance(self, u: float, z0: float, z1: float) -> None:
        """Advances one control period with torque u [N m] held and the torso moved z0 -> z1 [m]."""
        m, d, pc = self.model, self.data, self.pcfg
        n = self.substeps
        mocap = d.mocap_pos.reshape(-1)
        for j in range(n):
            if j > 0 or not self._measured:
                if pc[P_COMPLIANT] == 0.0:
                    mocap[int(pc[I_MOCAPZ])] = pc[P_ZNOM] + (z0 + (z1 - z0) * j / n)
                mujoco.mj_step1(m, d)
            zc = z0 + (z1 - z0) * j / n
            plant_forces(pc, d.qpos, d.qvel, d.ten_length, d.ten_velocity, d.ctrl, float(u),
                         zc, self._zp[1], self._zp[2], (self._k + j / n) * self.period_s)
            mujoco.mj_step2(m, d)
        self._measured = False
        self._k += 1

    def extras(self) -> np.ndarray:
        """Returns [torso_z_m, trolley1_x_m, trolley2_x_m, true rope force N] of the state."""
        extra = np.zeros(4)
        d = self.data
        plant_extras(self.pcfg, d.qpos, d.mocap_pos.reshape(-1), d.ten_length, d.ten_velocity,
                     self._zp, extra)
        return extra

    def set_generalized_state(self, phi_rad: float, x_w_m: float, phi_dot_rad_per_s: float,
                              x_w_dot_m_per_s: float) -> None:
        """Sets the lumped coordinates q = [phi, x_w] and q' (after reset; rigid screw x1 = r phi)."""
        m, d = self.model, self.data
        r = self.params.device.r_m_per_rad
        for name, q, v in (("x1", r * phi_rad, r * phi_dot_rad_per_s), ("xw", x_w_m, x_w_dot_m_per_s)):
            j = m.joint(name).id
            d.qpos[m.jnt_qposadr[j]] = q
            d.qvel[m.jnt_dofadr[j]] = v
        if self.model_options.screw != "gear":
            j = m.joint("motor").id
            d.qpos[m.jnt_qposadr[j]] = phi_rad
            d.qvel[m.jnt_dofadr[j]] = phi_dot_rad_per_s
        mujoco.mj_forward(m, d)

    # -- compiled fast path --------------------------------------------------------------
    def run_chunk(self, ctrl: Any, sv: np.ndarray, dt: float, k0: int, k1: int, log: np.ndarray,
                  log_every: int, acc: np.ndarray, win0: float, win1: float) -> int:
        """Runs periods k0..k1-1 inside mj_step with the compiled callback; returns the
        diverging k or -1 (the semantics of :func:`bws_mj.loop.run_plant_chunk`)."""
        if abs(dt - self.period_s) > 1e-12 * self.period_s:
            raise ScenarioError(f"run period {dt} s differs from the plant's period {self.period_s} s")
        if k0 != self._k:
            raise ScenarioError(f"run_chunk starts at period {k0}, but the plant is at period {self._k}")
        m, d, pc, ps = self.model, self.data, self.pcfg, self.pstate
        zp = np.zeros(3)
        torso(k0 * dt, sv, zp)  # the torso of t = k0 dt, as the loop evaluates it
        ps[S_ZP : S_ZP + 3] = zp
        if pc[P_COMPLIANT] == 0.0:  # placed as measure() would place it
            d.mocap_pos.reshape(-1)[int(pc[I_MOCAPZ])] = pc[P_ZNOM] + zp[0]
        ps[S_K] = k0
        ps[S_J] = 0
        ps[S_K1] = k1
        ps[S_DIV] = 0.0
        run = self._run
        run[R_DT], run[R_WIN0], run[R_WIN1], run[R_LOG_EVERY] = dt, win0, win1, log_every
        arrays = [(X_CFG, ctrl.cfg), (X_CST, ctrl.state), (X_COUT, ctrl.out), (X_SV, sv),
                  (X_LOG, log), (X_ACC, acc), (X_PCFG, pc), (X_PST, ps), (X_RUN, run),
                  (X_SCR, self._scratch),
                  (X_QPOS, d.qpos), (X_QVEL, d.qvel), (X_CTRL, d.ctrl), (X_TL, d.ten_length),
                  (X_TV, d.ten_velocity), (X_MOCAP, d.mocap_pos.reshape(-1))]
        cb = _compiled_callback()
        if not _ACTIVE.acquire(blocking=False):
            raise ScenarioError("another MuJoCo closed-loop run holds the process-global control callback")
        try:
            for slot, arr in arrays:
                _put(slot, arr)
            mujoco.set_mjcb_control(cb.ctypes)
            total = (k1 - k0) * self.substeps
            block = max(self.substeps, 1000 * self.substeps)
            done = 0
            while done < total and ps[S_DIV] == 0.0:
                n = min(block, total - done)
                mujoco.mj_step(m, d, nstep=n)
                done += n
        finally:
            mujoco.set_mjcb_control(None)
            _CTX[:] = 0
            _ACTIVE.release()
        self._measured = False
        if ps[S_DIV] != 0.0:
            self._k = int(ps[S_KDIV])
            return int(ps[S_KDIV])
        self._k = k1
        return -1

    # -- helpers -------------------------------------------------------------------------
    def rope_force_n(self) -> float:
        """Returns the true rope tension [N] of the current state (after measure or mj_forward)."""
        d, pc = self.data, self.pcfg
        ir = int(pc[I_ROPE])
        f, _ = rope_tension(pc, d.ten_length[ir], d.ten_velocity[ir] + pc[P_CZ] * self._zp[1])
        return float(f)

    def scene_model(self) -> mujoco.MjModel:
        """Returns the MjModel of scene.xml with this plant's parameters and effects applied."""
        return scene_model(self.params, **{k: v for k, v in self.options.items() if k != "seed"})


def scene_model(params: ParamSet, **effects: Any) -> mujoco.MjModel:
    """Returns the MjModel of mjcf/scene.xml (floor, lights, cameras) patched from params."""
    opts, _ = _options_from(effects)
    opts = ModelOptions(**{**opts.__dict__, "visual": True})
    return mjcf_build.build_model(params, scene=True, options=opts)


def replay_pose(data: mujoco.MjData, motor_angle_rad: float, trolley1_x_m: float,
                trolley2_x_m: float, torso_z_m: float) -> None:
    """Sets the pose of a logged instant (time-series columns) into data and runs mj_forward.

    Works on any model from this module (device or scene, either screw, either torso).
    """
    m = data.model
    if mjcf_build.has_joint(m, "motor"):
        data.qpos[m.jnt_qposadr[m.joint("motor").id]] = motor_angle_rad
    data.qpos[m.jnt_qposadr[m.joint("x1").id]] = trolley1_x_m
    data.qpos[m.jnt_qposadr[m.joint("xw").id]] = trolley2_x_m
    body = m.body("torso")
    if mjcf_build.has_joint(m, TORSO_JOINT):
        data.qpos[m.jnt_qposadr[m.joint(TORSO_JOINT).id]] = torso_z_m
    else:
        data.mocap_pos[m.body_mocapid[body.id], 2] = m.body_pos[body.id, 2] + torso_z_m
    data.qvel[:] = 0.0
    mujoco.mj_forward(m, data)


# ---- command line ------------------------------------------------------------------------
def add_effect_args(parser: argparse.ArgumentParser) -> None:
    """Adds the MuJoCo plant's effect switches (used with --plant mujoco)."""
    g = parser.add_argument_group("MuJoCo plant effects (with --plant mujoco; magnitudes in [multibody])")
    for name, (default, flag, help_text) in EFFECTS.items():
        if name == "screw":
            g.add_argument(flag, dest="mj_screw", choices=mjcf_build.SCREWS, default=default,
                           help=f"{help_text}")
        elif default is True:
            g.add_argument(flag, dest=f"mj_{name}", action="store_false", help=help_text)
        else:
            g.add_argument(flag, dest=f"mj_{name}", action="store_true", help=help_text)
    g.add_argument("--substeps", dest="mj_substeps", type=int, default=None, metavar="N",
                   help="physics steps per control period (default: from multibody.timestep_s, else the "
                        "fewest with a step <= multibody.max_timestep_s)")


def effect_options(args: argparse.Namespace) -> dict[str, Any]:
    """Returns the MujocoPlant keyword options named on the command line."""
    opts: dict[str, Any] = {}
    for name in EFFECTS:
        value = getattr(args, f"mj_{name}", EFFECTS[name][0])
        opts[name] = value
    sub = getattr(args, "mj_substeps", None)
    if sub is not None:
        if sub < 1:
            raise ScenarioError(f"--substeps must be a whole number >= 1, got {sub}")
        opts["substeps"] = sub
    return opts
