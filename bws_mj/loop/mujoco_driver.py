"""Returns the MuJoCo driver of the loop: each control period runs inside ``mj_step``.

A numba ``@cfunc`` installed with :func:`mujoco.set_mjcb_control` runs, at the first physics
substep of control period k, one period of the loop (:func:`bws_mj.loop.drivers.make_loop`, with
the plant's compiled ``sense`` and the controller's kernel), and at every substep the plant's
actuator inputs and the kinematic torso's hold; so a run costs no Python per step
(docs/mujoco_notes.md section 5). The callback reaches its arrays through a table of
addresses, and is compiled once per controller kernel and process (the loop and the
body inlined into it: one compilation, about 1 s).
"""

from __future__ import annotations

import threading
from typing import Any

import mujoco
import numba
import numpy as np
from numba import types
from numba.extending import intrinsic

from bws_mj.errors import ScenarioError
from bws_mj.loop.drivers import make_loop
from bws_mj.loop.period import ACCUMULATOR, GROUP_AT, views
from bws_mj.plants.mujoco.records import CONFIG, STATE
from bws_mj.scenarios import torso

# ---- the loop's own records (shared with the callback) ------------------------------------
#: The chunk's run parameters: fixed while it runs.
RUN = np.dtype([("dt", np.float64), ("win0", np.float64), ("win1", np.float64),
                ("log_every", np.int64)], align=True)
#: The loop's place in the run: its counters and what the callback holds over a period.
PLACE = np.dtype([
    ("k", np.int64), ("j", np.int64), ("k_end", np.int64), ("diverged", np.int64),
    ("k_div", np.int64), ("z0", np.float64), ("z1", np.float64), ("zd", np.float64),
    ("zdd", np.float64), ("u", np.float64), ("zp", np.float64, (3,)),
], align=True)
#: Each field's meaning and unit (tests/test_mujoco_records.py ties each to its field).
DOCS = {
    "dt": "control period T [s]",
    "win0": "start of the metrics window [s]",
    "win1": "end of the metrics window [s]",
    "log_every": "periods per logged row",
    "k": "current control period k",
    "j": "physics substep j within the period",
    "k_end": "the period the chunk ends before",
    "diverged": "1: the run diverged",
    "k_div": "the period it diverged in",
    "z0": "torso z_p(t) of the period [m]",
    "z1": "torso z_p(t + T) [m]",
    "zd": "torso z_p'(t) [m/s]",
    "zdd": "torso z_p''(t) [m/s^2]",
    "u": "torque held over the period [N m]",
    "zp": "torso motion [z_p m, z_p' m/s, z_p'' m/s^2] at the next period's start",
}


@numba.njit(cache=True)
def hold_advance(plant, k, u, z0, z1):  # pragma: no cover - compiled
    """Advances nothing: in the MuJoCo driver ``mj_step`` advances the plant; the callback
    holds u and moves the torso over the substeps (its :data:`PLACE` record)."""


def make_callback_body(loop: Any, forces: Any) -> Any:
    """Returns one physics step's share of the closed loop (called from the MuJoCo callback)
    for the loop of the plant's sense and the controller (:func:`bws_mj.loop.drivers.make_loop`
    with :func:`hold_advance`) and the plant's actuator inputs ``forces``.

    At the first substep of period k it runs period k of the loop; at every substep it
    writes the actuator inputs and moves the kinematic torso for the next physics step.
    """

    def body(ctl, out, est, sv, sig, log, acc, pc, ps, work, run, at, qpos, qvel, ctrl,
             ten_length, ten_velocity, mocap_pos):  # pragma: no cover - compiled
        if at.diverged != 0 or at.k >= at.k_end:
            return
        nsub = pc.substeps
        j = at.j
        dt = run.dt
        k = at.k
        if j == 0:
            plant = (pc, ps, work, qpos, qvel, ten_length, ten_velocity, mocap_pos)
            if loop(plant, ctl, out, est, sv, sig, dt, k, k + 1, log, run.log_every, acc,
                    run.win0, run.win1) >= 0:
                at.diverged = 1
                at.k_div = k
                return
            at.z0 = sig[GROUP_AT.torso]
            at.z1 = sig[GROUP_AT.torso_next]
            at.zd = sig[GROUP_AT.torso + 1]
            at.zdd = sig[GROUP_AT.torso + 2]
            at.u = out[0]  # the torque the period computed (torque_Nm)
        z0 = at.z0
        z1 = at.z1
        zc = z0 + (z1 - z0) * j / nsub
        forces(pc, ps, work, qpos, qvel, ten_length, ten_velocity, ctrl, at.u, zc, at.zd, at.zdd,
               (k + j / nsub) * dt)
        j += 1
        if j == nsub:
            j = 0
            k += 1
            zpn = at.zp
            torso(k * dt, sv, zpn)  # = the torso the next period evaluates at t = k dt
            znext = zpn[0]
            at.k = k
        else:
            znext = z0 + (z1 - z0) * j / nsub
        at.j = j
        if pc.compliant == 0.0:
            mocap_pos[pc.adr.mocap_z] = pc.z_nom + znext

    return body


# ---- the compiled MuJoCo callback --------------------------------------------------------
def _pointer_from_address(element: Any) -> Any:
    """Returns a numba intrinsic that turns an integer address into a pointer to ``element``."""
    ptr = types.CPointer(element)

    @intrinsic
    def to_pointer(typingctx, addr):  # pragma: no cover - compiled
        if not isinstance(addr, types.Integer):
            return None

        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], context.get_value_type(ptr))

        return ptr(addr), codegen

    return to_pointer


_f64_ptr = _pointer_from_address(types.float64)
_i64_ptr = _pointer_from_address(types.int64)
_config_ptr = _pointer_from_address(numba.from_dtype(CONFIG))
_state_ptr = _pointer_from_address(numba.from_dtype(STATE))
_run_ptr = _pointer_from_address(numba.from_dtype(RUN))
_place_ptr = _pointer_from_address(numba.from_dtype(PLACE))
_acc_ptr = _pointer_from_address(numba.from_dtype(ACCUMULATOR.dtype))  # the loop's record


@intrinsic
def _address_of(typingctx, ptr):  # pragma: no cover - compiled
    """Returns the address (int64) a raw pointer holds."""
    if not isinstance(ptr, (types.RawPointer, types.CPointer)):
        return None

    def codegen(context, builder, signature, args):
        return builder.ptrtoint(args[0], context.get_value_type(types.int64))

    return types.int64(ptr), codegen


#: The arrays the callback reaches, by name; each has 3 slots (address, length, columns).
CTX_ARRAYS = ("cfg", "cstate", "out", "est", "sv", "sig", "log", "acc", "config", "state",
              "work", "run", "place", "qpos", "qvel", "ctrl", "ten_length", "ten_velocity",
              "mocap_pos")


def _slot(name: str) -> int:
    """Returns the first of the 3 slots of the callback array ``name`` (CTX_ARRAYS)."""
    return 3 * CTX_ARRAYS.index(name)


X_CFG, X_CST, X_OUT, X_EST = _slot("cfg"), _slot("cstate"), _slot("out"), _slot("est")
X_SV, X_SIG, X_LOG, X_ACC = _slot("sv"), _slot("sig"), _slot("log"), _slot("acc")
X_CONFIG, X_STATE, X_WORK = _slot("config"), _slot("state"), _slot("work")
X_RUN, X_PLACE = _slot("run"), _slot("place")
X_QPOS, X_QVEL, X_CTRL = _slot("qpos"), _slot("qvel"), _slot("ctrl")
X_TL, X_TV, X_MOCAP = _slot("ten_length"), _slot("ten_velocity"), _slot("mocap_pos")
#: The address of the run's mjData: the callback does nothing for any other (MuJoCo calls
#: the process-global callback from every mj_forward and model compile, in any thread:
#: the MCAP logger compiles its 3D scene while a run steps).
X_DATA = 3 * len(CTX_ARRAYS)
CTX_SIZE = X_DATA + 1
#: Lives for the whole process: its address is compiled into the callback.
_CTX = np.zeros(CTX_SIZE, dtype=np.int64)
_CTX_ADDR = int(_CTX.ctypes.data)
_CALLBACKS: dict[tuple[Any, ...], Any] = {}
_ACTIVE = threading.Lock()


def compiled_callback(control: Any, sense: Any, forces: Any, ctl_dtypes: tuple[Any, Any]) -> Any:
    """Returns the control callback for a controller kernel on records of ``ctl_dtypes``
    (its cfg's and its state's numpy dtypes) and the plant's compiled sense and forces
    (compiled on first use per kernel, ~1 s)."""
    key = (control, sense, forces, *ctl_dtypes)
    if key in _CALLBACKS:
        return _CALLBACKS[key]
    ctx_addr = _CTX_ADDR
    cfg_ptr = _pointer_from_address(numba.from_dtype(ctl_dtypes[0]))
    cst_ptr = _pointer_from_address(numba.from_dtype(ctl_dtypes[1]))
    # Inlined into the callback: one compilation per process and kernel, not three.
    loop = numba.njit(inline="always")(make_loop(sense, control, hold_advance, views))
    body = numba.njit(inline="always")(make_callback_body(loop, forces))

    @numba.cfunc(types.void(types.voidptr, types.voidptr))  # nopython is the default
    def _cb(m, d):  # pragma: no cover - compiled
        c = numba.carray(_i64_ptr(ctx_addr), (CTX_SIZE,))
        if _address_of(d) != c[X_DATA]:  # not the run's data: another thread's MuJoCo call
            return

        def arr(slot):
            return numba.carray(_f64_ptr(c[slot]), (c[slot + 1],))

        def arr2(slot):
            return numba.carray(_f64_ptr(c[slot]), (c[slot + 1], c[slot + 2]))

        cfg = numba.carray(cfg_ptr(c[X_CFG]), (1,))  # the controller's records (1,)
        cst = numba.carray(cst_ptr(c[X_CST]), (1,))
        acc = numba.carray(_acc_ptr(c[X_ACC]), (1,))  # the loop's accumulator record (1,)
        # The records: an element of a raw array of one (its fields read in place).
        pc = numba.carray(_config_ptr(c[X_CONFIG]), (1,))[0]
        ps = numba.carray(_state_ptr(c[X_STATE]), (1,))[0]
        run = numba.carray(_run_ptr(c[X_RUN]), (1,))[0]
        at = numba.carray(_place_ptr(c[X_PLACE]), (1,))[0]
        body((cfg, cst), arr(X_OUT), arr(X_EST), arr(X_SV), arr(X_SIG), arr2(X_LOG),
             acc, pc, ps, arr2(X_WORK), run, at, arr(X_QPOS), arr(X_QVEL),
             arr(X_CTRL), arr(X_TL), arr(X_TV), arr(X_MOCAP))

    _CALLBACKS[key] = _cb
    return _cb


#: The record each record slot holds (every other slot: float64; the controller's two are
#: records of its own dtypes, whose types the callback was compiled for).
_RECORDS = {X_CONFIG: CONFIG, X_STATE: STATE, X_RUN: RUN, X_PLACE: PLACE,
            X_ACC: ACCUMULATOR.dtype}


def _put(slot: int, arr: np.ndarray) -> None:
    if slot in (X_CFG, X_CST):  # the controller's records (1,)
        if arr.shape != (1,) or arr.dtype.names is None or not arr.flags.c_contiguous:
            raise TypeError(f"callback array in slot {slot} must be a C-contiguous record (1,)")
    else:
        want = _RECORDS.get(slot, np.dtype(np.float64))
        if arr.dtype != want or not arr.flags.c_contiguous:
            raise TypeError(f"callback array in slot {slot} must be C-contiguous {want}")
    _CTX[slot] = arr.ctypes.data
    if arr.ndim == 2:
        _CTX[slot + 1], _CTX[slot + 2] = arr.shape
    else:
        _CTX[slot + 1] = arr.size


def run_mujoco_chunk(kernels: Any, controller: Any, sv: np.ndarray, sig: np.ndarray, dt: float,
                     k0: int, k1: int, log: np.ndarray, log_every: int, acc: np.ndarray,
                     win0: float, win1: float) -> int:
    """Runs periods k0..k1-1 of a MuJoCo plant inside mj_step with the compiled callback;
    returns the diverging k or -1."""
    plant = kernels.plant
    kern = controller.kernel()
    if len(kern.args) != 2:
        raise ScenarioError(
            f"the MuJoCo driver runs controller kernels on (cfg, state); {controller.name} has "
            f"{len(kern.args)} arrays"
        )
    if abs(dt - plant.period_s) > 1e-12 * plant.period_s:
        raise ScenarioError(f"run period {dt} s differs from the plant's period {plant.period_s} s")
    if k0 != plant.period_index:
        raise ScenarioError(f"the run starts at period {k0}, but the plant is at {plant.period_index}")
    m, d, pc = plant.model, plant.data, plant.config[0]
    place = np.zeros(1, PLACE)  # the loop's place in this chunk (its counters)
    at = place[0]
    torso(k0 * dt, sv, at["zp"])  # the torso of t = k0 dt, as the period evaluates it
    if pc["compliant"] == 0.0:  # placed as measure() would place it
        d.mocap_pos.reshape(-1)[pc["adr"]["mocap_z"]] = pc["z_nom"] + at["zp"][0]
    at["k"], at["j"], at["k_end"], at["diverged"] = k0, 0, k1, 0
    run = np.zeros(1, RUN)
    run[0] = (dt, win0, win1, log_every)
    arrays = [(X_CFG, kern.args[0]), (X_CST, kern.args[1]), (X_OUT, controller.out),
              (X_EST, np.ascontiguousarray(controller.estimate_view())), (X_SV, sv), (X_SIG, sig),
              (X_LOG, log), (X_ACC, acc), (X_CONFIG, plant.config), (X_STATE, plant.state),
              (X_WORK, plant.work), (X_RUN, run), (X_PLACE, place),
              (X_QPOS, d.qpos), (X_QVEL, d.qvel), (X_CTRL, d.ctrl), (X_TL, d.ten_length),
              (X_TV, d.ten_velocity), (X_MOCAP, d.mocap_pos.reshape(-1))]
    cb = compiled_callback(kern.step, kernels.sense, kernels.forces,
                           (kern.args[0].dtype, kern.args[1].dtype))
    if not _ACTIVE.acquire(blocking=False):
        raise ScenarioError("another MuJoCo closed-loop run holds the process-global control callback")
    try:
        for slot, a in arrays:
            _put(slot, a)
        _CTX[X_DATA] = d._address
        mujoco.set_mjcb_control(cb.ctypes)
        total = (k1 - k0) * plant.substeps
        block = max(plant.substeps, 1000 * plant.substeps)
        done = 0
        while done < total and at["diverged"] == 0:
            n = min(block, total - done)
            mujoco.mj_step(m, d, nstep=n)
            done += n
    finally:
        mujoco.set_mjcb_control(None)
        _CTX[:] = 0
        _ACTIVE.release()
    if at["diverged"] != 0:
        plant.mark_period(int(at["k_div"]))
        return int(at["k_div"])
    plant.mark_period(k1)
    return -1
