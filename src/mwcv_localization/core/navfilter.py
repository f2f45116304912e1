"""The navigation filter the fusion core composes: the nominal INS state, its error-state KF
and the states appended to it (issue 15 item 6). No rclpy.

:class:`NavFilter` owns :class:`~.ins.NavState` (``nav``) and :class:`~.eskf.ErrorStateKF`
(``kf``) and does what every measurement part needs: mechanise (:meth:`NavFilter.propagate`),
propagate the covariance (:meth:`NavFilter.propagate_cov`), update and inject
(:meth:`NavFilter.update`, :meth:`NavFilter.consider_update`, :meth:`NavFilter.inject`).

* **Covariance rate** (decision, :mod:`.fusion` 'Covariance rate'). The mechanisation runs at
  the IMU rate; the covariance is propagated every ``cov_period_s`` (and right before every
  update) with ``F`` from the mean specific force and attitude over the period:
  ``Phi = I + F T + (F T)^2 / 2`` and the matching ``Qd`` (:func:`~.ins.discretize`). The
  bias estimates decay as their Gauss-Markov means over the same ``T``.
* **Appended states** (:class:`StateBlock`): the error state is the 15-state layout of
  :mod:`.ins` plus blocks a part appends (the odometer scale, :mod:`.constraints`; the
  receiver clock, :mod:`.tight`). A block gives its own ``Phi``/``Qd`` over ``T`` (placed on
  its diagonal block, uncorrelated with the INS errors in ``F``), propagates its nominal
  value, and takes its slice of every injected ``dx``; ``along_track`` blocks are left alone
  by the along-track consider update.
"""
from __future__ import annotations

import math

import numpy as np

from .eskf import ErrorStateKF, NonFiniteError, UpdateResult, scalar_update
from .imu_noise import ImuNoise
from . import jit as _jit
from .jit import kernel
from .ins import ATT, BA, BG, POS, VEL, NavState, discretize, error_dynamics, imu_step, \
    mechanize, process_noise, propagate_cov15, propagate_cov_blocks, propagate_step, \
    reorthonormalize
from .params import FusionParams
from .rotation import skew
from .types import Counters


class StateBlock:
    """Error states appended after the 15 INS states (subclass per kind).

    ``index`` is set by :meth:`NavFilter.add_block`; ``size`` rows; ``along_track``: the
    along-track consider update must not correct it."""

    size = 1
    along_track = False
    index: int = -1

    @property
    def slice(self) -> slice:
        return slice(self.index, self.index + self.size)

    def transition(self, T: float) -> tuple[np.ndarray | None, np.ndarray]:
        """``(Phi, Qd)`` of the block over ``T`` (``Phi`` None: identity)."""
        raise NotImplementedError

    def propagate_nominal(self, T: float) -> None:
        """Advance the block's nominal value over ``T`` (before the covariance)."""

    def inject(self, dx: np.ndarray) -> None:
        """Add the block's slice of an error-state estimate to its nominal value."""


@kernel()
def reset_attitude(P: np.ndarray, d0: float, d1: float, d2: float) -> np.ndarray:
    """``G P G^T`` for the reset Jacobian ``G = I + [d x]`` on the attitude block only (``d``:
    half the injected attitude error; a kernel, :mod:`.jit`): ``G`` is the identity elsewhere,
    so only those rows and columns change (``G_a P_a*``, then ``* G_a^T``; the same sums
    without the exact zeros of the 15x15 products, issue 18; the caller symmetrises)."""
    Ga = np.array(((1.0, -d2, d1), (d2, 1.0, -d0), (-d1, d0, 1.0)))
    P = P.copy()
    P[6:9] = Ga @ P[6:9]
    P[:, 6:9] = P[:, 6:9] @ Ga.T
    return P


class NavFilter:
    """Nominal state + error-state KF + appended blocks (module docstring)."""

    def __init__(self, params: FusionParams, noise: ImuNoise, counters: Counters,
                 reference: bool = False, jit: bool = False) -> None:
        self.p = params
        self.reference = reference  # True: the numpy mechanisation (propagate docstring)
        # the kernels of the fast path, compiled by numba or as Python (core/jit.py)
        self.jit = bool(jit) and not reference
        self._step = _jit.pick(propagate_step, self.jit)
        self._cov15 = _jit.pick(propagate_cov15, self.jit)
        self._covn = _jit.pick(propagate_cov_blocks, self.jit)
        self._imu_step = _jit.pick(imu_step, self.jit)
        self._reset = _jit.pick(reset_attitude, self.jit)
        self._scalar = _jit.pick(scalar_update, self.jit)
        self._v_floats: tuple = (None, None)  # (nav.v_enu_mps, as floats)
        self.noise = noise
        self.counters = counters  # cov_repair is counted here
        self.nav: NavState | None = None
        self.kf: ErrorStateKF | None = None
        self.blocks: list[StateBlock] = []
        self._qc_version = -1
        self.Qc = None
        self.refresh_qc()
        self._T_acc = 0.0
        self._fn_acc = np.zeros(3)
        self._C_acc = np.zeros((3, 3))
        self._steps = 0
        # (C_bn, as 9 floats, b_g, as floats, b_a, as floats) of _propagate_floats
        self._floats: tuple = (None,) * 6

    # ------------------------------------------------------------------ life cycle
    def start(self, nav: NavState, P0: np.ndarray) -> None:
        """A new 15-state filter at ``nav`` (the blocks are appended again when used)."""
        self.nav = nav
        self.kf = ErrorStateKF(P0)
        self.kf.scalar_kernel = self._scalar
        self.blocks = []

    def drop(self) -> None:
        """No filter (it failed): the next self-initialisation starts a new one."""
        self.nav = None
        self.kf = None
        self.blocks = []
        self._T_acc, self._fn_acc, self._C_acc = 0.0, np.zeros(3), np.zeros((3, 3))

    def add_block(self, block: StateBlock, P_block: np.ndarray) -> None:
        """Append ``block`` with the prior covariance ``P_block`` (uncorrelated)."""
        n = self.kf.n
        P = np.zeros((n + block.size, n + block.size))
        P[:n, :n] = self.kf.P
        P[n:, n:] = P_block
        self.kf = ErrorStateKF(P)
        self.kf.scalar_kernel = self._scalar
        block.index = n
        self.blocks.append(block)

    def refresh_qc(self) -> None:
        """Continuous process noise from the effective densities (:class:`ImuNoise`)."""
        if self._qc_version != self.noise.version:
            p = self.p
            self.Qc = process_noise(self.noise.accel, self.noise.gyro, p.accel_bias_std,
                                    p.accel_bias_tau_s, p.gyro_bias_std, p.gyro_bias_tau_s)
            self._qc_version = self.noise.version

    # ------------------------------------------------------------------ prediction
    def propagate(self, dt: float, w_raw, f_raw) -> None:
        """Mechanise over ``dt`` with raw (biased) mean rates; sub-steps for long intervals;
        the covariance every ``cov_period_s``.

        Decision (issue 18): the mechanisation runs on Python floats
        (:func:`~.ins.mechanize_floats`, its accumulators too); ``reference=True`` keeps the
        straightforward numpy one (:func:`~.ins.mechanize`), against which
        tests/unit/localization/test_fusion_fast.py bounds the difference on a whole drive."""
        if not self.reference:
            self._propagate_floats(dt, w_raw, f_raw)
            return
        nav = self.nav
        p = self.p
        n = 1 if dt <= 0.05 else int(math.ceil(dt / 0.02))
        h = dt / n
        for _ in range(n):
            f_n = mechanize(nav, w_raw - nav.b_g_radps, f_raw - nav.b_a_mps2, h)
            self._T_acc += h
            self._fn_acc += f_n * h
            self._C_acc += nav.C_bn * h
            self._steps += 1
            if self._steps % 128 == 0:
                nav.C_bn = reorthonormalize(nav.C_bn)
            if self._T_acc >= p.cov_period_s:
                self.propagate_cov()

    def _propagate_floats(self, dt: float, w_raw, f_raw) -> None:
        """:meth:`propagate` on floats: one kernel call per step (compiled in ``mwcv fuse``,
        core/jit.py): :func:`~.ins.imu_step` (the mechanisation, its accumulators and, when due,
        the covariance step) for the 15-state filter, :func:`~.ins.propagate_step` with appended
        blocks (their covariance then in :meth:`propagate_cov`)."""
        nav = self.nav
        p = self.p
        n = 1 if dt <= 0.05 else int(math.ceil(dt / 0.02))
        h = dt / n
        w = tuple(w_raw.tolist()) if isinstance(w_raw, np.ndarray) else tuple(w_raw)
        f = tuple(f_raw.tolist()) if isinstance(f_raw, np.ndarray) else tuple(f_raw)
        if isinstance(self._fn_acc, np.ndarray):  # after a propagate_cov or a reset
            self._fn_acc = tuple(self._fn_acc.tolist())
            self._C_acc = tuple(self._C_acc.ravel().tolist())
        step = self._step
        for _ in range(n):
            # the attitude, velocity and biases as floats, kept with the arrays they were read
            # from (no code writes into these arrays: every change assigns a new one; issue 18)
            cache = self._floats
            if cache[0] is nav.C_bn:
                C0 = cache[1]
            else:
                C0 = tuple(nav.C_bn.ravel().tolist())
            if cache[2] is nav.b_g_radps and cache[4] is nav.b_a_mps2:
                bg, ba = cache[3], cache[5]
            else:
                bg, ba = tuple(nav.b_g_radps.tolist()), tuple(nav.b_a_mps2.tolist())
                cache = (None, None, nav.b_g_radps, bg, nav.b_a_mps2, ba)
            va, vf = self._v_floats
            ve, vn, vu = vf if va is nav.v_enu_mps else nav.v_enu_mps.tolist()
            if not self.blocks:  # the step and, when due, the covariance: one kernel (issue 18)
                if self._qc_version != self.noise.version:
                    self.refresh_qc()
                lat, lon, hh, ve, vn, vu, C1, self._fn_acc, self._C_acc, self._T_acc, P, bg1, \
                    ba1, status = self._imu_step(
                        float(nav.lat_rad), float(nav.lon_rad), float(nav.h_m), ve, vn, vu, C0,
                        w, f, bg, ba, h, self._fn_acc, self._C_acc, self._T_acc,
                        p.cov_period_s, self.kf.P, self.Qc, float(p.accel_bias_tau_s),
                        float(p.gyro_bias_tau_s))
            else:
                lat, lon, hh, ve, vn, vu, C1, self._fn_acc, self._C_acc = step(
                    float(nav.lat_rad), float(nav.lon_rad), float(nav.h_m), ve, vn, vu, C0, w,
                    f, bg, ba, h, self._fn_acc, self._C_acc)
                self._T_acc += h
                status = -1
            nav.lat_rad, nav.lon_rad, nav.h_m = lat, lon, hh
            v = (ve, vn, vu)
            nav.v_enu_mps = np.array(v)
            self._v_floats = (nav.v_enu_mps, v)
            nav.C_bn = np.array(C1).reshape(3, 3)
            self._steps += 1
            if status > 0:  # the covariance step was taken (or failed) in the kernel
                if status == 2:
                    raise NonFiniteError("navigation state became non-finite")
                self.kf._P = P
                if status == 3:
                    raise NonFiniteError("error covariance became non-finite")
                nav.b_a_mps2, nav.b_g_radps = np.array(ba1), np.array(bg1)
                cache = (None, None, nav.b_g_radps, bg1, nav.b_a_mps2, ba1)
            self._floats = (nav.C_bn, C1) + cache[2:]
            if self._steps % 128 == 0:
                nav.C_bn = reorthonormalize(nav.C_bn)
            if status < 0 and self._T_acc >= p.cov_period_s:
                self.propagate_cov()  # resets the accumulators (numpy zeros)
                self._fn_acc, self._C_acc = (0.0, 0.0, 0.0), (0.0,) * 9

    def propagate_cov(self) -> None:
        """Bring the covariance to the nominal state's time (module docstring)."""
        T = self._T_acc
        if T <= 0.0:
            return
        for b in self.blocks:
            b.propagate_nominal(T)
        nav = self.nav
        # a sum is finite iff every term is (the state's 15 numbers cannot overflow): summed as
        # floats (issue 18: ndarray.sum's wrapper costs more than these 13 additions)
        if not math.isfinite(nav.lat_rad + nav.lon_rad + nav.h_m + sum(nav.v_enu_mps.tolist())
                             + sum(nav.C_bn.ravel().tolist())):
            raise NonFiniteError("navigation state became non-finite")
        self.refresh_qc()
        p = self.p
        fn_acc = np.asarray(self._fn_acc)  # lists of floats on the fast path
        C_acc = np.asarray(self._C_acc).reshape(3, 3)
        if not self.blocks and not self.reference:  # one kernel (core/jit.py, issue 18)
            fm = fn_acc / T
            fe, fn, fu = fm.tolist()
            ve, vn, vu = nav.v_enu_mps.tolist()
            self.kf._P = self._cov15(self.kf.P, float(nav.lat_rad), float(nav.h_m), ve, vn, vu,
                                     fe, fn, fu, C_acc / T, self.Qc, T, float(p.accel_bias_tau_s),
                                     float(p.gyro_bias_tau_s))
            self._after_cov(T)
            return
        if not self.reference:  # appended states (the clock, the odometer scale): one kernel
            fe, fn, fu = (fn_acc / T).tolist()
            ve, vn, vu = nav.v_enu_mps.tolist()
            Phi_x, Qd_x = self._block_transition(T)
            self.kf._P = self._covn(self.kf.P, float(nav.lat_rad), float(nav.h_m), ve, vn, vu,
                                    fe, fn, fu, np.ascontiguousarray(C_acc / T), self.Qc, T,
                                    float(p.accel_bias_tau_s), float(p.gyro_bias_tau_s), Phi_x,
                                    Qd_x)
            self._after_cov(T)
            return
        F = error_dynamics(nav, fn_acc / T, C_acc / T, p.accel_bias_tau_s, p.gyro_bias_tau_s)
        Phi, Qd = discretize(F, self.Qc, T)
        if self.blocks:
            n, m = self.kf.n, Phi.shape[0]
            Phi_n, Qd_n = np.eye(n), np.zeros((n, n))
            Phi_n[:m, :m], Qd_n[:m, :m] = Phi, Qd
            for b in self.blocks:
                Pb, Qb = b.transition(T)
                if Pb is not None:
                    Phi_n[b.slice, b.slice] = Pb
                Qd_n[b.slice, b.slice] = Qb
            Phi, Qd = Phi_n, Qd_n
        self.kf.predict(Phi, Qd)
        self._after_cov(T)

    def _block_transition(self, T: float) -> tuple[np.ndarray, np.ndarray]:
        """``(Phi_x, Qd_x)``: the appended states' transition and process noise over ``T``, each
        block's on its diagonal block (offset by the 15 INS states)."""
        k = self.kf.n - 15
        Phi_x, Qd_x = np.eye(k), np.zeros((k, k))
        for b in self.blocks:
            s = slice(b.index - 15, b.index - 15 + b.size)
            Pb, Qb = b.transition(T)
            if Pb is not None:
                Phi_x[s, s] = Pb
            Qd_x[s, s] = Qb
        return Phi_x, Qd_x

    def _after_cov(self, T: float) -> None:
        """The end of :meth:`propagate_cov`: the finiteness check, the bias decay, the reset."""
        nav = self.nav
        p = self.p
        if not math.isfinite(float(np.add.reduce(self.kf.P.ravel()))):  # (ndarray.sum's reduction)
            raise NonFiniteError("error covariance became non-finite")
        # Gauss-Markov mean decay of the bias estimates over T (consistent with F_baba, F_bgbg)
        nav.b_a_mps2 = nav.b_a_mps2 * math.exp(-T / p.accel_bias_tau_s)
        nav.b_g_radps = nav.b_g_radps * math.exp(-T / p.gyro_bias_tau_s)
        self._T_acc = 0.0
        self._fn_acc = np.zeros(3)
        self._C_acc = np.zeros((3, 3))

    # ------------------------------------------------------------------ updates
    def inject(self, dx: np.ndarray) -> None:
        """Closed loop: ``dx`` into the nominal state and the blocks, then the reset Jacobian
        ``G = I + [dphi/2 x]`` on the attitude block; a repaired ``P`` is counted."""
        self.nav.inject(dx)
        for b in self.blocks:
            b.inject(dx[b.slice])
        if self.reference:
            G = np.eye(self.kf.n)
            G[ATT, ATT] += 0.5 * skew(dx[ATT])
            self.kf.reset_jacobian(G)
        else:  # G is the identity but for its attitude block (reset_attitude, a kernel)
            d0, d1, d2 = (0.5 * dx[ATT]).tolist()
            self.kf._P = self._reset(self.kf.P, d0, d1, d2)
        if not self.kf.check_and_repair():
            self.counters.cov_repair += 1

    def update(self, y, H, R, gate: float = math.inf, R_gate=None) -> UpdateResult:
        """Gated error-state update at the nominal state's time; injected when accepted."""
        self.propagate_cov()
        if R_gate is None and not self.reference and np.shape(H)[0] == 1:
            res = self.kf.update_scalar(y, H, R, gate)  # one row in O(n^2) (issue 18)
        else:
            res = self.kf.update(y, H, R, gate, R_gate=R_gate)
        if res.accepted:
            self.inject(res.dx)
        return res

    def consider_update(self, y, H, R, gate: float = math.inf, channel: str = "along_track"
                        ) -> UpdateResult:
        """Update that leaves one channel alone (Schmidt "consider" states,
        :meth:`~.eskf.ErrorStateKF.consider_update`); used for the vertical NHC row and, with
        ``odom_consider_vertical``, the odometer row.

        The along-track channel is the forward position and velocity (body x), the pitch (body
        y attitude), the x accelerometer bias and the y gyro bias. A car's vertical body
        velocity is not zero but follows its suspension pitch, which is proportional to the
        longitudinal acceleration (squat and dive; measured on the comma2k19 drive against its
        reference orientation: ~0.5 deg per m/s^2, 0.1-0.3 m/s at highway speed). An optimal
        update turns that violation into pitch, i.e. into a forward acceleration error
        ``g dtheta``, exactly the channel an outage cannot observe; it doubled the 30 s outage
        error there. This update removes those components from the optimal gain ``K`` (body x
        from the position and velocity rows, body y from the attitude rows, the two bias
        rows, ``along_track`` blocks such as the odometer scale) and keeps the covariance exact
        for that gain with the Joseph form ``P = (I - K H) P (I - K H)^T + K R K^T``; the
        vertical row then corrects the vertical velocity (and altitude), not the pitch.

        ``channel="vertical"`` leaves the vertical channel alone instead: up position and
        velocity, pitch, the y gyro bias and the z accelerometer bias.
        """
        self.propagate_cov()
        C = self.nav.C_bn
        M = np.eye(self.kf.n)  # the gain projection (ErrorStateKF.consider_update)
        M[ATT, ATT] = np.eye(3) - np.outer(C[:, 1], C[:, 1])
        M[BG.start + 1, BG.start + 1] = 0.0
        if channel == "vertical":
            M[POS.start + 2, POS.start + 2] = M[VEL.start + 2, VEL.start + 2] = 0.0  # ENU up
            M[BA.start + 2, BA.start + 2] = 0.0
        else:
            Px = np.eye(3) - np.outer(C[:, 0], C[:, 0])
            M[POS, POS] = Px
            M[VEL, VEL] = Px
            M[BA.start, BA.start] = 0.0
            for b in self.blocks:
                if b.along_track:
                    M[b.slice, b.slice] = 0.0
        res = self.kf.consider_update(y, H, R, M, gate)
        if res.accepted:
            self.inject(res.dx)
        return res


__all__ = ["NavFilter", "StateBlock"]
