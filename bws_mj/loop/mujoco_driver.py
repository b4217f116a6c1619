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
from bws_mj.plants.mujoco.kernels import (
    I_MOCAPZ,
    P_COMPLIANT,
    P_NSUB,
    P_ZNOM,
    S_DIV,
    S_J,
    S_K,
    S_K1,
    S_KDIV,
    S_U,
    S_Z0,
    S_Z1,
    S_ZD,
    S_ZDD,
    S_ZP,
)
from bws_mj.scenarios import torso

# ---- run parameters (float array shared with the callback) -------------------------------
R_DT, R_WIN0, R_WIN1, R_LOG_EVERY = range(4)


@numba.njit(cache=True)
def hold_advance(plant, k, u, z0, z1):  # pragma: no cover - compiled
    """Advances nothing: in the MuJoCo driver ``mj_step`` advances the plant; the callback
    holds u and moves the torso over the substeps (``pstate``)."""


def make_callback_body(loop: Any, forces: Any) -> Any:
    """Returns one physics step's share of the closed loop (called from the MuJoCo callback)
    for the loop of the plant's sense and the controller (:func:`bws_mj.loop.drivers.make_loop`
    with :func:`hold_advance`) and the plant's actuator inputs ``forces``.

    At the first substep of period k it runs period k of the loop; at every substep it
    writes the actuator inputs and moves the kinematic torso for the next physics step.
    """

    def body(ctl, out, est, sv, sig, log, acc, pcfg, pstate, run, qpos, qvel, ctrl, ten_length,
             ten_velocity, mocap_pos):  # pragma: no cover - compiled
        if pstate[S_DIV] != 0.0 or pstate[S_K] >= pstate[S_K1]:
            return
        nsub = int(pcfg[P_NSUB])
        j = int(pstate[S_J])
        dt = run[R_DT]
        k = int(pstate[S_K])
        if j == 0:
            plant = (pcfg, pstate, qpos, qvel, ten_length, ten_velocity, mocap_pos)
            if loop(plant, ctl, out, est, sv, sig, dt, k, k + 1, log, int(run[R_LOG_EVERY]), acc,
                    run[R_WIN0], run[R_WIN1]) >= 0:
                pstate[S_DIV] = 1.0
                pstate[S_KDIV] = k
                return
            pstate[S_Z0] = sig[GROUP_AT.torso]
            pstate[S_Z1] = sig[GROUP_AT.torso_next]
            pstate[S_ZD] = sig[GROUP_AT.torso + 1]
            pstate[S_ZDD] = sig[GROUP_AT.torso + 2]
            pstate[S_U] = out[0]  # the torque the period computed (torque_Nm)
        z0 = pstate[S_Z0]
        z1 = pstate[S_Z1]
        zc = z0 + (z1 - z0) * j / nsub
        forces(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, ctrl, pstate[S_U], zc,
               pstate[S_ZD], pstate[S_ZDD], (k + j / nsub) * dt)
        j += 1
        if j == nsub:
            j = 0
            k += 1
            zpn = pstate[S_ZP : S_ZP + 3]
            torso(k * dt, sv, zpn)  # = the torso the next period evaluates at t = k dt
            znext = zpn[0]
            pstate[S_K] = k
        else:
            znext = z0 + (z1 - z0) * j / nsub
        pstate[S_J] = j
        if pcfg[P_COMPLIANT] == 0.0:
            mocap_pos[int(pcfg[I_MOCAPZ])] = pcfg[P_ZNOM] + znext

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
_acc_ptr = _pointer_from_address(numba.from_dtype(ACCUMULATOR.dtype))  # the loop's record
_i64_ptr = _pointer_from_address(types.int64)


@intrinsic
def _address_of(typingctx, ptr):  # pragma: no cover - compiled
    """Returns the address (int64) a raw pointer holds."""
    if not isinstance(ptr, (types.RawPointer, types.CPointer)):
        return None

    def codegen(context, builder, signature, args):
        return builder.ptrtoint(args[0], context.get_value_type(types.int64))

    return types.int64(ptr), codegen


#: The arrays the callback reaches, by name; each has 3 slots (address, length, columns).
CTX_ARRAYS = ("cfg", "cstate", "out", "est", "sv", "sig", "log", "acc", "pcfg", "pstate", "run",
              "qpos", "qvel", "ctrl", "ten_length", "ten_velocity", "mocap_pos")
(X_CFG, X_CST, X_OUT, X_EST, X_SV, X_SIG, X_LOG, X_ACC, X_PCFG, X_PST, X_RUN,
 X_QPOS, X_QVEL, X_CTRL, X_TL, X_TV, X_MOCAP) = range(0, 3 * len(CTX_ARRAYS), 3)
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

        cfg = numba.carray(cfg_ptr(c[X_CFG]), (1,))  # the controller's records (1,)
        cst = numba.carray(cst_ptr(c[X_CST]), (1,))
        log = numba.carray(_f64_ptr(c[X_LOG]), (c[X_LOG + 1], c[X_LOG + 2]))
        acc = numba.carray(_acc_ptr(c[X_ACC]), (1,))  # the loop's accumulator record (1,)
        body((cfg, cst), arr(X_OUT), arr(X_EST), arr(X_SV), arr(X_SIG), log,
                      acc, arr(X_PCFG), arr(X_PST), arr(X_RUN), arr(X_QPOS), arr(X_QVEL),
                      arr(X_CTRL), arr(X_TL), arr(X_TV), arr(X_MOCAP))

    _CALLBACKS[key] = _cb
    return _cb


def _put(slot: int, arr: np.ndarray) -> None:
    if slot in (X_CFG, X_CST, X_ACC):  # records (1,): the callback reads their type
        if arr.shape != (1,) or arr.dtype.names is None or not arr.flags.c_contiguous:
            raise TypeError(f"callback array in slot {slot} must be a C-contiguous record (1,)")
        if slot == X_ACC and arr.dtype != ACCUMULATOR.dtype:
            raise TypeError("the callback's accumulator must be of period.ACCUMULATOR's dtype")
    elif arr.dtype != np.float64 or not arr.flags.c_contiguous:
        raise TypeError(f"callback array in slot {slot} must be C-contiguous float64")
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
    m, d, pc, ps = plant.model, plant.data, plant.pcfg, plant.pstate
    zp = ps[S_ZP : S_ZP + 3]
    torso(k0 * dt, sv, zp)  # the torso of t = k0 dt, as the period evaluates it
    if pc[P_COMPLIANT] == 0.0:  # placed as measure() would place it
        d.mocap_pos.reshape(-1)[int(pc[I_MOCAPZ])] = pc[P_ZNOM] + zp[0]
    ps[S_K] = k0
    ps[S_J] = 0
    ps[S_K1] = k1
    ps[S_DIV] = 0.0
    run = np.array([dt, win0, win1, log_every], dtype=float)
    arrays = [(X_CFG, kern.args[0]), (X_CST, kern.args[1]), (X_OUT, controller.out),
              (X_EST, np.ascontiguousarray(controller.estimate_view())), (X_SV, sv), (X_SIG, sig),
              (X_LOG, log), (X_ACC, acc), (X_PCFG, pc), (X_PST, ps), (X_RUN, run),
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
        while done < total and ps[S_DIV] == 0.0:
            n = min(block, total - done)
            mujoco.mj_step(m, d, nstep=n)
            done += n
    finally:
        mujoco.set_mjcb_control(None)
        _CTX[:] = 0
        _ACTIVE.release()
    if ps[S_DIV] != 0.0:
        plant.mark_period(int(ps[S_KDIV]))
        return int(ps[S_KDIV])
    plant.mark_period(k1)
    return -1
