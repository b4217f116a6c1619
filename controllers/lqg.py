"""Returns the ``lqg`` controller: discrete LQR on the sampled plant with its delay and a
force-error integral, a steady-state Kalman filter, torso feedforward (beyond the paper).

Design (:func:`design`, recomputed from ``[lqg]``'s weights, the device and the control
period each time the controller is built; deterministic):

- plant: Eq. (1) with x = [phi, x_w, phi', x_w'], torque u, torso z as the exogenous
  input w = [z, z', z''] of z''' = 0; sampled exactly (ZOH on u, w exact for z''' = 0);
  N = ``delay_periods`` states d of pure delay (u[k] acts over [k + N, k + N + 1));
- regulator equations: Pi, Gamma with Pi S = A Pi + B Gamma + E, C_F Pi = D for the
  exogenous v = [w; F_ref, F_ref', F_ref''] (zero force error along any torso and
  reference of that model): the feedforward, through the delay;
- LQR (DARE) on [x - Pi v; d - Pi_d v; q], q the integral of the force error, weights
  q_force (on F), q_integral, q_velocity (on phi'), r_torque;
- Kalman filter (DARE, steady state) on [theta_a, theta_a', F + k_l z_hat] with the torque
  disturbance and a trolley-2 force disturbance as process noise;
- torso filter (DARE): z, z', z'' from the z samples alone (white jerk, z-sensor noise).

The gains come from scipy.linalg.solve_discrete_are (tests/test_lqg.py checks them against
python-control's dlqr and dlqe: the same gains); the controllers' floor imports no
python-control (its import costs 0.3 s, and only the design study needs it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from bws_mj.errors import ParameterError
from bws_mj.params import DeviceParams, LqgParams, ParamSet
from controllers import kernel_lqg as KL
from controllers.base import Controller, ControllerKernel
from controllers.registry import register


@dataclass(frozen=True)
class LqgDesign:
    """Returns the matrices of one design (see the module docstring)."""

    period_s: float
    delay_periods: int
    Phi: np.ndarray  # (4,4)
    Gam: np.ndarray  # (4,)
    Pw: np.ndarray  # (4,3) torso state -> plant
    Sd: np.ndarray  # (3,3)
    Lw: np.ndarray  # (3,) torso filter gain
    Lx: np.ndarray  # (4,3) observer gain
    Kx: np.ndarray  # (4 + N,) LQR on [x; d]
    Kq: float  # LQR on q
    Gv: np.ndarray  # (6,) feedforward of [w; ref]
    Pi: np.ndarray  # (4 + N, 6)
    Gamma: np.ndarray  # (6,)
    lqr: tuple = ()  # (A, B, Q, R) of the LQR's DARE
    kalman: tuple = ()  # (Phi, Cm, Qn, Rn) of the Kalman filter's DARE


def device_model(dev: DeviceParams) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Returns (A, Bu, Bz, Bf) of the controller's model of Eq. (1): x' = A x + Bu u + Bz z
    + Bf f (f a force on trolley 2)."""
    _, Bm, Km, _ = dev.matrices()  # M, B, K of Eqs. (3)-(5)
    kl = dev.rope_stiffness_n_per_m
    iz, mw = dev.rotor_inertia_kgm2, dev.trolley2_mass_kg
    Minv = np.diag([1.0 / iz, 1.0 / mw])
    A = np.zeros((4, 4))
    A[0:2, 2:4] = np.eye(2)
    A[2:4, 0:2] = -Minv @ Km
    A[2:4, 2:4] = -Minv @ Bm
    Bu = np.array([0.0, 0.0, 1.0 / iz, 0.0])
    Bz = np.array([0.0, 0.0, 0.0, 2.0 * kl / mw])
    Bf = np.array([0.0, 0.0, 0.0, 1.0 / mw])
    return A, Bu, Bz, Bf


def _sampled(dev: DeviceParams, T: float) -> tuple[np.ndarray, ...]:
    A, Bu, Bz, Bf = device_model(dev)
    n = 4 + 1 + 1 + 3  # x, u, f, w
    big = np.zeros((n, n))
    big[:4, :4] = A
    big[:4, 4] = Bu
    big[:4, 5] = Bf
    big[:4, 6] = Bz  # w[0] = z drives the plant
    big[6, 7] = 1.0  # z' = w1
    big[7, 8] = 1.0  # w1' = w2
    E = scipy.linalg.expm(big * T)
    return E[:4, :4], E[:4, 4], E[:4, 5], E[:4, 6:9], E[6:9, 6:9]


def _torso_filter(T: float, psd: float, noise_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Returns (Sd, Lw): the 3-state torso model and its steady-state filter gain."""
    S = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    # Van Loan: exact discrete covariance of white jerk of density psd
    G = np.zeros((6, 6))
    G[:3, :3] = -S
    G[:3, 3:] = psd * np.outer([0, 0, 1.0], [0, 0, 1.0])
    G[3:, 3:] = S.T
    E = scipy.linalg.expm(G * T)
    Sd = E[3:, 3:].T
    Qw = Sd @ E[:3, 3:]
    Qw = 0.5 * (Qw + Qw.T)
    C = np.array([[1.0, 0.0, 0.0]])
    R = np.array([[noise_m**2]])
    P = scipy.linalg.solve_discrete_are(Sd.T, C.T, Qw, R)
    Lw = (P @ C.T) @ np.linalg.inv(C @ P @ C.T + R)
    return Sd, Lw[:, 0]


def with_delay(Phi: np.ndarray, Gam: np.ndarray,
               delay_periods: int) -> tuple[np.ndarray, np.ndarray]:
    """Returns (A, B) of the sampled plant (Phi (4,4), Gam (4,)) with ``delay_periods``
    periods of input delay as states d_1..d_N after x: the torque u[k] enters d_1 and acts on
    the plant from d_N, N periods later (N = 0: no delay states). Shapes (4+N, 4+N), (4+N, 1)."""
    N = int(delay_periods)
    n = 4 + N
    A = np.zeros((n, n))
    B = np.zeros((n, 1))
    A[:4, :4] = Phi
    if N == 0:
        B[:4, 0] = Gam
    else:
        A[:4, 4 + N - 1] = Gam  # the oldest torque acts now
        B[4, 0] = 1.0  # d_1[k+1] = u[k]
        for i in range(1, N):
            A[4 + i, 4 + i - 1] = 1.0
    return A, B


def design(params: ParamSet, period_s: float) -> LqgDesign:
    """Returns the gains of ``params.lqg`` for the device of ``params`` at ``period_s``."""
    lq: LqgParams = params.lqg
    dev = params.device
    T = float(period_s)
    N = int(lq.delay_periods)
    kl = dev.rope_stiffness_n_per_m
    Phi, Gam, Gf, Pw, Sd3 = _sampled(dev, T)
    n = 4 + N
    A, B = with_delay(Phi, Gam, N)
    # exogenous v = [z, z', z'', Fr, Fr', Fr''], each triple of z''' = 0
    Sv = scipy.linalg.block_diag(Sd3, Sd3)
    Ev = np.zeros((n, 6))
    Ev[:4, :3] = Pw
    Cf = np.zeros((1, n))
    Cf[0, 1] = 2.0 * kl  # F = k_l (2 x_w - z)
    Dv = np.array([[kl, 0.0, 0.0, 1.0, 0.0, 0.0]])  # F_ref - F = Dv v - Cf xi
    # regulator equations: Pi Sv = A Pi + B Gamma + Ev, Cf Pi = Dv
    In, I6 = np.eye(n), np.eye(6)
    M = np.zeros((6 * n + 6, 6 * n + 6))
    M[: 6 * n, : 6 * n] = np.kron(Sv.T, In) - np.kron(I6, A)
    M[: 6 * n, 6 * n :] = -np.kron(I6, B)
    M[6 * n :, : 6 * n] = np.kron(I6, Cf)
    rhs = np.concatenate([Ev.reshape(-1, order="F"), Dv.reshape(-1, order="F")])
    sol = np.linalg.solve(M, rhs)
    Pi = sol[: 6 * n].reshape((n, 6), order="F")
    Gamma = sol[6 * n :]
    # LQR on [xi; q], q[k+1] = q + T (F_ref - F)
    Aa = np.zeros((n + 1, n + 1))
    Aa[:n, :n] = A
    Aa[n, :n] = -T * Cf[0]
    Aa[n, n] = 1.0
    Ba = np.vstack([B, [[0.0]]])
    Q = np.zeros((n + 1, n + 1))
    Q[:n, :n] += lq.q_force_per_n2 * (Cf.T @ Cf)
    Q[2, 2] += lq.q_velocity_s2_per_rad2
    Q[n, n] += lq.q_integral_per_n2s2
    R = np.array([[lq.r_torque_per_nm2]])
    try:
        P = scipy.linalg.solve_discrete_are(Aa, Ba, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ParameterError(
            f"lqg: the LQR has no stabilising solution for these weights ({exc})") from None
    K = np.linalg.solve(R + Ba.T @ P @ Ba, Ba.T @ P @ Aa)[0]
    Kx, Kq = K[:n], float(K[n])
    Gv = Gamma + Kx @ Pi
    if not lq.torso_feedforward:
        Gv = Gv.copy()
        Gv[:3] = 0.0
    # Kalman filter of x on ym = [phi, phi', 2 k_l x_w]
    Cm = np.zeros((3, 4))
    Cm[0, 0], Cm[1, 2], Cm[2, 1] = 1.0, 1.0, 2.0 * kl
    Qn = lq.torque_noise_nm**2 * np.outer(Gam, Gam) + lq.trolley_force_noise_n**2 * np.outer(Gf, Gf)
    Rn = np.diag([lq.angle_noise_rad**2, lq.velocity_noise_rad_per_s**2, lq.force_noise_n**2])
    try:
        Pk = scipy.linalg.solve_discrete_are(Phi.T, Cm.T, Qn, Rn)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ParameterError(
            f"lqg: the Kalman filter has no solution for these noises ({exc})") from None
    Lx = Pk @ Cm.T @ np.linalg.inv(Cm @ Pk @ Cm.T + Rn)
    Sd, Lw = _torso_filter(T, lq.torso_jerk_psd_m2_per_s5, lq.torso_noise_m)
    return LqgDesign(T, N, Phi, Gam, Pw, Sd, Lw, Lx, Kx, Kq, Gv, Pi, Gamma,
                     (Aa, Ba, Q, R), (Phi, Cm, Qn, Rn))


def make_cfg(d: LqgDesign, kl: float, umax: float) -> np.ndarray:
    """Returns the kernel's cfg array of design ``d`` (:mod:`controllers.kernel_lqg`)."""
    cfg = KL.CONFIG.new()
    c = cfg[0]
    c["delay_periods"], c["dt"], c["u_max"], c["k_l"] = d.delay_periods, d.period_s, umax, kl
    c["phi"] = d.Phi
    c["gam"] = d.Gam
    c["pw"] = d.Pw
    c["sd"] = d.Sd
    c["lw"] = d.Lw
    c["lx"] = d.Lx
    c["kx"] = d.Kx[:4]
    c["kd"][: d.delay_periods] = d.Kx[4:]
    c["kq"] = d.Kq
    c["gv"] = d.Gv
    return cfg


@register
class LqgController(Controller):
    """Returns the LQG controller of ``params.lqg`` at the control period (module docstring).

    ``torque_limit_nm`` [N m] (None: ``lqg.torque_limit_nm``; 0: no bound) clips the torque
    with anti-windup.
    """

    name = "lqg"
    adaptive = False

    def __init__(self, params: ParamSet, period_s: float, torque_limit_nm: float | None = None):
        super().__init__(params, period_s)
        umax = params.lqg.torque_limit_nm if torque_limit_nm is None else float(torque_limit_nm)
        if not (np.isfinite(umax) and umax >= 0.0):
            raise ParameterError(
                f"lqg.torque_limit_nm must be a finite number >= 0 [N m] (0: no bound), "
                f"got {umax!r}"
            )
        self.design = design(params, self.period_s)
        self.torque_limit_nm = umax
        self.cfg = make_cfg(self.design, params.device.rope_stiffness_n_per_m, umax)
        self.state = KL.STATE.new()
        self._a = params.device.a_vector()
        self.reset()

    def reset(self) -> None:
        """Returns the controller to t = 0: every estimate, the delay line and q at 0."""
        super().reset()
        self.state[...] = 0

    def state_arrays(self) -> dict[str, np.ndarray]:
        """Returns the live state: the record (1,) of x_pred, the delay line, q, w_pred."""
        return {"state": self.state}

    def dynamic_slots(self) -> list[int]:
        """Returns the slots of ``flat(state)`` (:func:`bws_mj.record.flat`) that the design
        uses (for linearising): x_pred, the delay line's first N, q, w_pred."""
        n = self.design.delay_periods
        rec = KL.STATE
        return [*rec.slots("x_pred"), *rec.slots("delay")[:n], *rec.slots("q"),
                *rec.slots("w_pred")]

    def kernel(self) -> ControllerKernel:
        """Returns the LQG kernel on this controller's arrays."""
        return ControllerKernel(KL.lqg_step, (self.cfg, self.state))

    def step(self, t: float, meas: np.ndarray, ref: np.ndarray) -> float:
        """Returns the motor torque [N m] for one control period and advances the state."""
        return float(KL.lqg_step(self.cfg, self.state, float(t), np.asarray(meas, float),
                                 np.asarray(ref, float), self.out))

    def estimate_view(self) -> np.ndarray:
        """Returns the nominal a (8,) (the LQG adapts nothing)."""
        return self._a
