"""Ground-vehicle constraints in motion and the wheel odometer (module docstring of
:mod:`.fusion`, 'Constraints' and 'Odometer'). No rclpy.

* :class:`NonHolonomic`: above ``nhc_min_speed_mps``, at ``nhc_rate_hz``, zero lateral
  velocity of ``nhc_point_m`` (optimal update, or with ``nhc_lateral_consider_along_track`` a
  consider update) and zero vertical velocity (:meth:`NonHolonomic.vertical_var`).
* :class:`Odometer`: the forward speed of ``odom_point_m`` with its scale error as an appended
  state (:class:`ScaleState`) in mode ``loose``.

Both use the pure rows of :mod:`.measurements` and update through the
:class:`~.navfilter.NavFilter`.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from . import jit as _jit
from . import measurements as meas
from .eskf import chi2_gate, scalar_update, spd_ok
from .ins import inject_state
from .measurements import nhc_row
from .jit import kernel
from .navfilter import NavFilter, StateBlock, reset_attitude
from .params import FusionParams
from .types import Counters, OdometerSpeed

from mwcv_msgs_py.units import NS_PER_S as _NS


def add_rate(acc: list, w) -> None:
    """``acc += w`` for a running sum of 3 floats (the NHC's, the odometer's, the standstill
    detector's mean rates)."""
    a, b, c = w
    acc[0] += a
    acc[1] += b
    acc[2] += c


@kernel(calls=(nhc_row, scalar_update, spd_ok, inject_state, reset_attitude))
def nhc_update(lat: float, lon: float, h: float, v: np.ndarray, C: np.ndarray, b_a: np.ndarray,
               b_g: np.ndarray, b_g_row: np.ndarray, P: np.ndarray, w_raw: np.ndarray,
               point_b: np.ndarray, row: int, r: float, gate: float) -> tuple:
    """One NHC row's update in one kernel call (:mod:`.jit`; issue 18, fifth pass: the two rows'
    Python at 10 Hz, ~20 numpy calls each, was a sixth of ``mwcv fuse``): the row
    (:func:`~.measurements.nhc_row`), the scalar update (:func:`~.eskf.scalar_update`), the
    symmetrisation and Cholesky test of :meth:`~.eskf.ErrorStateKF.check_and_repair`, the
    injection (:func:`~.ins.inject_state`), the reset (:func:`~.navfilter.reset_attitude`) and
    the test again: what :meth:`~.navfilter.NavFilter.update` does for one row, in its order.

    ``b_g_row``: the gyro bias the row is linearised at (``NavFilter.update`` propagates the
    covariance, and with it decays the biases, after the caller built the row).
    Returns ``(status, y, h, lat, lon, h, v, C, b_a, b_g, P)`` (``y``, ``h``: the row): status 1
    accepted (the new state), 0 refused by the gate (the state as given), -1 anything else (a
    non-finite row, a covariance the Cholesky test refuses: the caller runs
    ``NavFilter.update`` of the row, which raises or repairs as it does; the state as
    given)."""
    y0, hr = nhc_row(C, v, b_g_row, lat, w_raw, point_b, row, P.shape[0])
    if not math.isfinite(y0 + r + hr.sum()):
        return -1, y0, hr, lat, lon, h, v, C, b_a, b_g, P
    accepted, nis, P1, dx = scalar_update(P, hr, y0, r, gate)
    if not accepted:
        return 0, y0, hr, lat, lon, h, v, C, b_a, b_g, P
    P1 = 0.5 * (P1 + P1.T)
    if not (spd_ok(P1) and math.isfinite(P1.sum())):
        return -1, y0, hr, lat, lon, h, v, C, b_a, b_g, P
    lat1, lon1, h1, v1, C1, ba1, bg1 = inject_state(lat, lon, h, v, C, b_a, b_g, dx)
    P2 = reset_attitude(P1, 0.5 * dx[6], 0.5 * dx[7], 0.5 * dx[8])
    P2 = 0.5 * (P2 + P2.T)
    if not (spd_ok(P2) and math.isfinite(P2.sum())):
        return -1, y0, hr, lat, lon, h, v, C, b_a, b_g, P
    return 1, y0, hr, lat1, lon1, h1, v1, C1, ba1, bg1, P2


class NonHolonomic:
    """The non-holonomic constraint rows (module docstring)."""

    def __init__(self, params: FusionParams, nf: NavFilter, counters: Counters) -> None:
        self.p = params
        self.nf = nf
        self.counters = counters
        self.point_b = np.asarray(params.nhc_point_m, dtype=float)
        self.active = False
        self._w_sum = [0.0, 0.0, 0.0]  # raw gyro sum / count since the last NHC update
        self._n = 0
        self._next_ns: int | None = None
        self._prev_v: tuple | None = None  # (stamp, v_enu) at the last vertical NHC row
        self._kernel = _jit.pick(nhc_update, nf.jit)

    def add_rate(self, w_b) -> None:
        """One raw rate sample (3 floats): summed on floats, the same additions as numpy's
        (issue 18: a numpy ``+=`` per sample and consumer cost more than the sum)."""
        add_rate(self._w_sum, w_b)
        self._n += 1

    def measurement(self, w_raw) -> tuple[np.ndarray, np.ndarray]:
        """Innovation and design matrix: rows lateral (y) and, with ``nhc_vertical``,
        vertical (z) (:func:`~.measurements.nhc_model`)."""
        return meas.nhc_model(self.nf.nav, self.point_b, self.nf.kf.n, w_raw,
                              self.p.nhc_vertical)

    def step(self, stamp: int, standstill: bool) -> None:
        """After an IMU step (not at a standstill: the ZUPT says more)."""
        p = self.p
        nf = self.nf
        if not p.nhc_enabled or standstill:
            self.active = False
            return
        if self._next_ns is not None and stamp < self._next_ns:
            return
        self._next_ns = stamp + int(_NS / p.nhc_rate_hz)
        w_mean = np.array(self._w_sum) / max(self._n, 1)
        self._w_sum, self._n = [0.0, 0.0, 0.0], 0
        v = nf.nav.v_enu_mps
        self.active = math.hypot(v[0], v[1]) >= p.nhc_min_speed_mps
        if not self.active:
            return
        gate = chi2_gate(p.gate_probability, 1)
        # lateral row: the optimal (Kalman) update by default
        ok = self._update(1, w_mean, p.nhc_std_mps**2, gate,
                          p.nhc_lateral_consider_along_track)
        self.counters.nhc += int(ok)
        self.counters.nhc_rejected += int(not ok)
        if p.nhc_vertical:  # vertical row, after the lateral injection
            ok = self._update(2, w_mean, self.vertical_var(stamp), gate,
                              p.nhc_vertical_consider_along_track)
            self.counters.nhc_vertical += int(ok)
            self.counters.nhc_vertical_rejected += int(not ok)

    def _update(self, row: int, w_mean: np.ndarray, var: float, gate: float,
                consider: bool) -> bool:
        """One row (1 lateral, 2 vertical) updated, or refused by its gate (False): the kernel
        :func:`nhc_update` for an optimal update of the 15-state filter, else (and when the
        kernel says -1) :meth:`~.navfilter.NavFilter.update` / ``consider_update`` of the row of
        :meth:`measurement`."""
        nf = self.nf
        if not (consider or nf.reference or nf.blocks):
            nav = nf.nav
            bg_row = nav.b_g_radps  # the row at the state before NavFilter.update's first step:
            nf.propagate_cov()  # the covariance to now (and the bias decay)
            C = nav.C_bn if nav.C_bn.flags.c_contiguous else np.ascontiguousarray(nav.C_bn)
            st, y0, hr, lat, lon, h, v, C, ba, bg, P = self._kernel(
                float(nav.lat_rad), float(nav.lon_rad), float(nav.h_m), nav.v_enu_mps, C,
                nav.b_a_mps2, nav.b_g_radps, bg_row, nf.kf.P, w_mean, self.point_b, row,
                float(var), float(gate))
            if st >= 0:
                if st == 1:
                    nav.lat_rad, nav.lon_rad, nav.h_m = lat, lon, h
                    nav.v_enu_mps, nav.C_bn, nav.b_a_mps2, nav.b_g_radps = v, C, ba, bg
                    nf.kf._P = P
                return st == 1
            # the row as built before the covariance step; NavFilter.update raises or repairs
            return nf.update(np.array([y0]), hr.reshape(1, -1), np.array([[var]]),
                             gate).accepted
        y, H = self.measurement(w_mean)
        up = nf.consider_update if consider else nf.update
        return up(y[row - 1:row], H[row - 1:row], np.array([[var]]), gate).accepted

    def vertical_var(self, stamp: int) -> float:
        """Variance of the vertical NHC row: ``nhc_vertical_std_mps^2 + (k a v)^2``.

        A car's body pitches on its suspension with the longitudinal acceleration ``a``
        (squat/dive, ``k = nhc_suspension_pitch_deg_per_mps2``: ~0.5 deg per m/s^2 measured on
        the comma2k19 car against its reference orientation), so its vertical body velocity is
        ``v sin(k a)``, not zero, while it accelerates or brakes. Decision (issue 15): the row is
        an optimal update by default, because between stops it is the only measurement of
        pitch in an outage (the engine vibration's broadband gyro part random-walks the pitch
        by ~1 deg in 30 s, and every 0.1 deg of pitch is 0.017 m/s^2 of gravity along track:
        53 m in one 30 s outage when the row was a consider update), and its sigma carries the
        suspension term so that the squat of a pull-away or the dive of a braking does not
        become a pitch error. ``a`` is the along-body-x change of the filter's velocity since
        the last NHC update (the raw specific force would need the pitch it is to correct).

        The term is x ``2 tau f`` (``tau = nhc_suspension_corr_s``, ``f = nhc_rate_hz``; at
        least 1): the squat lasts as long as the acceleration, so the rows see one error, not
        independent ones (a Gauss-Markov error of time constant ``tau`` weighs as white noise
        of variance x ``2 tau f`` at rate ``f``). Counted as white, a 3 s pull-away tilted the
        pitch by 1 deg in outages (issue 15, the early 10 s outages of test_fusion_drives).
        """
        nav = self.nf.nav
        k = math.radians(self.p.nhc_suspension_pitch_deg_per_mps2)
        prev, self._prev_v = self._prev_v, (stamp, nav.v_enu_mps.copy())
        var = self.p.nhc_vertical_std_mps**2
        if k <= 0.0 or prev is None or stamp <= prev[0] or stamp - prev[0] > 0.5 * _NS:
            return var
        x_b = nav.C_bn[:, 0]
        a = float(x_b @ (nav.v_enu_mps - prev[1])) / ((stamp - prev[0]) / _NS)
        v = float(x_b @ nav.v_enu_mps)
        n_c = max(1.0, 2.0 * self.p.nhc_suspension_corr_s * self.p.nhc_rate_hz)
        return var + n_c * (k * a * v) ** 2


class ScaleState(StateBlock):
    """The odometer scale error ``s`` (measured = (1 + s) true): a random walk of
    ``odom_scale_rw`` per sqrt(s); along track (the consider update leaves it alone)."""

    size = 1
    along_track = True

    def __init__(self, odometer: "Odometer", rw: float) -> None:
        self.odometer = odometer
        self.rw = rw

    def transition(self, T: float):
        return None, np.array([[self.rw**2 * T]])

    def inject(self, dx: np.ndarray) -> None:
        self.odometer.scale += float(dx[0])


class Odometer:
    """Forward-speed updates (module docstring of :mod:`.fusion`, 'Odometer').

    ``advance_to(stamp)``: the core's, bringing the filter to a measurement's stamp."""

    def __init__(self, params: FusionParams, nf: NavFilter, counters: Counters, warn: Callable,
                 advance_to: Callable) -> None:
        self.p = params
        self.nf = nf
        self.counters = counters
        self._warn = warn
        self._advance_to = advance_to
        self.point_b = np.asarray(params.odom_point_m, dtype=float)
        self.scale = 0.0  # estimate of the odometer scale error s (measured = (1+s) true)
        self._block = ScaleState(self, params.odom_scale_rw)
        self._next_ns: int | None = None
        self._w_sum = [0.0, 0.0, 0.0]  # raw gyro sum / count since the last odometer update
        self._n = 0
        self.last: tuple[int, float] | None = None  # (stamp, speed) last processed
        self.ok_ns: int | None = None  # stamp of the last accepted odometer update

    @property
    def index(self) -> int | None:
        """Index of the scale-factor state (None: not in the filter)."""
        return self._block.index if self._block in self.nf.blocks else None

    def add_rate(self, w_b) -> None:
        add_rate(self._w_sum, w_b)  # mean rate for the odometer's omega x l (like the NHC's)
        self._n += 1

    def motion(self, stamp: int) -> bool | None:
        """The odometer at ``stamp`` says moving (True, above ``odom_still_mps``) / stopped
        (False); None without a sample younger than ``odom_timeout_s`` (stale or absent)."""
        o = self.last
        if o is None or stamp - o[0] > self.p.odom_timeout_s * _NS or o[0] > stamp:
            return None
        return abs(o[1]) > self.p.odom_still_mps

    def active(self, t_ns: int | None) -> bool:
        """An update was accepted within ``odom_timeout_s`` of ``t_ns``."""
        return self.ok_ns is not None and t_ns is not None and \
            t_ns - self.ok_ns <= self.p.odom_timeout_s * _NS

    def add_scale_state(self) -> None:
        """Append the odometer scale factor (prior ``odom_scale_std``, uncorrelated)."""
        self.nf.add_block(self._block, np.array([[max(self.p.odom_scale_std, 1e-6) ** 2]]))
        self.scale = 0.0

    def measurement(self, speed_mps: float, w_raw) -> tuple[np.ndarray, np.ndarray, float]:
        """Innovation, design matrix and predicted true forward speed
        (:func:`~.measurements.odom_model`)."""
        return meas.odom_model(self.nf.nav, self.point_b, self.nf.kf.n, w_raw, self.scale,
                               self.index, speed_mps)

    def on_speed(self, m: OdometerSpeed, t_ns: int | None, w_last) -> None:
        """One forward speed from the queue (``t_ns``: the filter time, None before it runs).

        Decimated to ``odom_rate_hz`` on a fixed time grid (the first sample of each period;
        the white-noise sigma of one sample stays honest, averaging would shift its time).
        Applied at the sample's stamp, gated at ``gate_probability`` (1 dof); a rejected sample
        changes nothing. In mode loose the scale-factor state is appended on the first update.
        """
        p = self.p
        nf = self.nf
        if nf.nav is not None and m.stamp_ns < t_ns:
            self._warn("late", "forward speed older than the filter time dropped")
            return
        self.last = (m.stamp_ns, m.speed_mps)
        if nf.nav is None:
            return
        period = int(round(_NS / p.odom_rate_hz))
        if self._next_ns is not None and m.stamp_ns < self._next_ns:
            return
        self._next_ns = (m.stamp_ns // period + 1) * period
        self._advance_to(m.stamp_ns)
        if self.index is None and p.odom_scale_state and p.mode == "loose":
            self.add_scale_state()
        w_mean = np.array(self._w_sum) / self._n if self._n else None
        self._w_sum, self._n = [0.0, 0.0, 0.0], 0
        y, H, v_fwd = self.measurement(m.speed_mps, w_last if w_mean is None else w_mean)
        R = m.var
        if self.index is None:  # the scale error as noise (raw modes, or odom_scale_state off)
            R += (p.odom_scale_std * v_fwd) ** 2
        gate = chi2_gate(p.gate_probability, 1)
        if p.odom_consider_vertical:
            res = nf.consider_update(y, H, np.array([[R]]), gate, channel="vertical")
        else:
            res = nf.update(y, H, np.array([[R]]), gate)
        c = self.counters
        if res.accepted:
            c.odom += 1
            self.ok_ns = m.stamp_ns
        else:
            c.odom_rejected += 1
            self._warn("odom_rejected", f"forward speed {m.speed_mps:.2f} m/s rejected by the gate "
                       f"(NIS {res.nis:.1f})", count=False)


__all__ = ["NonHolonomic", "Odometer", "ScaleState"]
