"""Four discrete PID heading controllers, one per front wheel (thesis ch.8, Table 8-1).

Each wheel i gets the same heading reference r and measurement psi [deg] and computes the
two-degree-of-freedom (setpoint-weighted) PID of Astrom & Hagglund::

    u_i = Kp_i (b r - psi) + Ki_i * integral(r - psi) dt + Kd_i * d/dt(c r - psi) (filtered)

``b`` = ``c`` = 1 is the one-degree-of-freedom PID of eq. 8-1 acting on e = r - psi; ``c`` = 0
puts the derivative on the measurement. The weights change only how the reference enters, not
the loop (its poles, margins and the disturbance response are those of b = c = 1).

Decision on eq. 8-1 (thesis-gaps): the thesis prints U = Kp(1 + 1/(Ki s) + Kd s) E with the
Table 8-1 values. Read literally (Ki as an integral *time*) the four loops acting together on the
ch.7 plant are unstable (closed-loop poles at +0.30 rad/s); read as the parallel form
Kp + Ki/s + Kd s (Ki, Kd as gains) they are stable. We use the parallel form; the check is
``tests/unit/heading_ctrl/test_pid.py::test_ideal_form_is_unstable_parallel_is_stable``.

Implementation choices (beyond the thesis):

* setpoint weights ``b`` (proportional) and ``c`` (derivative), defaults b = c = 1, chosen by
  measurement (docs/controllers.md, "2-DOF PID"): with the derivative on the measurement alone
  (c = 0) the unlimited 25 deg step settles in 6.0 s instead of 0.21 s (python-control gives the
  same, ``tests/unit/heading_ctrl/test_pid.py``): with c = 0 the reference enters only through the P and
  I terms, while Table 8-1's derivative gains (R2: Kd -0.945 against Kp 0.08) are large; with the limit 3
  the two settle alike (1.12 vs 1.24 s at 100 Hz, 1 sample delay) and c = 1 rises faster (0.53 vs
  0.73 s). The price of c = 1 is a one-sample derivative kick on a reference *step* (clipped at the
  limit); a ramp reference (the follower's) has none. b < 1 only slows the step. A first-order
  filter of time constant ``tf_s`` on the derivative;
* backward-Euler integral and derivative (the discrete poles stay inside the unit circle for
  any sample time);
* output clipping at ``limit`` with conditional-integration anti-windup (an integrator stops
  when its wheel is saturated and the error would push it further). Back-calculation was
  tried first: it lets the derivative kicks of the large Kd of PID2 leak into the integrator,
  and with the tiny Ki of PID2 that offset never decays (R2 then sits at the limit);
* bumpless transfer: :meth:`PidBank.reset_bumpless` sets the integrators so that the output
  continues from the command that was applied before.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Table 8-1: PID1..PID4 act on R1, R2, L1, L2.
TABLE_8_1 = {
    "kp": (-2.672, 0.0801, 1.626, 1.268),
    "ki": (-4.449, 0.016, 1.488, 1.129),
    "kd": (-0.0515, -0.945, -0.031, -0.066),
}


@dataclass
class PidGains:
    """Parallel-form gains for the four wheels (R1 R2 L1 L2), per degree of heading error."""

    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    tf_s: float = 0.2  # derivative filter time constant [s]
    b: float = 1.0  # setpoint weight of the proportional term (1: on the error)
    c: float = 1.0  # setpoint weight of the derivative term (0: on the measurement, 1: on the error)

    @classmethod
    def thesis(cls, **kw) -> "PidGains":
        return cls(np.array(TABLE_8_1["kp"]), np.array(TABLE_8_1["ki"]), np.array(TABLE_8_1["kd"]), **kw)

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            v = np.asarray(getattr(self, name), dtype=float).reshape(-1)
            if v.shape != (4,) or not np.all(np.isfinite(v)):
                raise ValueError(f"PID gain {name} must be 4 finite numbers (R1 R2 L1 L2), got {v}")
            setattr(self, name, v)
        if not (self.tf_s > 0.0 and np.isfinite(self.tf_s)):
            raise ValueError(f"derivative filter time constant tf_s must be > 0, got {self.tf_s}")
        for name in ("b", "c"):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f"PID setpoint weight {name} must be in [0, 1], got {v}")
            setattr(self, name, v)


class PidBank:
    """Four PIDs sharing one heading error, stepped at a fixed sample time.

    Parameters
    ----------
    gains : PidGains
    dt_s : float
        Sample time [s].
    limit : float
        Output clip per wheel [plant input unit]; ``inf`` for none.

    Examples
    --------
    >>> bank = PidBank(PidGains.thesis(), dt_s=0.01, limit=3.0)
    >>> u = bank.step(ref_deg=10.0, meas_deg=0.0)
    >>> u.shape
    (4,)
    """

    def __init__(self, gains: PidGains, dt_s: float, limit: float = np.inf) -> None:
        if not (np.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s must be positive and finite, got {dt_s}")
        if not limit > 0.0:
            raise ValueError(f"limit must be > 0 (inf for none), got {limit}")
        self.g = gains
        self.dt_s = float(dt_s)
        self.limit = float(limit)
        self._a = gains.tf_s / (gains.tf_s + dt_s)  # derivative filter pole
        self._b = 1.0 / (gains.tf_s + dt_s)
        self.reset()

    def reset(self) -> None:
        self.i_term = np.zeros(4)  # integrator contribution to u, per wheel
        self.d_filt = 0.0  # filtered d(c r - psi)/dt [deg/s]
        self.prev_d_in: float | None = None  # c r - psi at the previous step
        self.u = np.zeros(4)
        self.saturated = False

    def reset_bumpless(self, u_applied, ref_deg: float, meas_deg: float) -> None:
        """Continue smoothly from the command ``u_applied`` that another controller produced."""
        u_applied = np.asarray(u_applied, dtype=float).reshape(4)
        self.d_filt = 0.0
        self.prev_d_in = self.g.c * float(ref_deg) - float(meas_deg)
        self.i_term = u_applied - self.g.kp * (self.g.b * ref_deg - meas_deg)
        self.u = u_applied.copy()

    def step(self, ref_deg: float, meas_deg: float) -> np.ndarray:
        """One control step: returns the clipped commands R1 R2 L1 L2."""
        g, h = self.g, self.dt_s
        e = ref_deg - meas_deg
        d_in = g.c * ref_deg - meas_deg
        if self.prev_d_in is None:
            self.prev_d_in = d_in
        self.d_filt = self._a * self.d_filt + self._b * (d_in - self.prev_d_in)
        self.prev_d_in = d_in
        di = g.ki * h * e  # backward Euler
        v = g.kp * (g.b * ref_deg - meas_deg) + self.i_term + di + g.kd * self.d_filt
        u = np.clip(v, -self.limit, self.limit)
        # conditional integration: freeze the wheels whose output is clipped and whose
        # integrator increment points further into the limit
        wind = (v != u) & (np.sign(di) == np.sign(v))
        self.i_term = self.i_term + np.where(wind, 0.0, di)
        self.saturated = bool(np.any(u != v))
        self.u = u
        return u.copy()

    def linear_ss(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Minimal discrete (A, B, C, D) of the unclipped bank from e [deg] to u (4,).

        All four wheels see the same error, so one integrator state and one derivative-filter
        state serve all of them (the per-wheel integrators of :meth:`step` are ``Ki_i`` times
        the shared one while nothing saturates). For loop analysis the derivative acts on e
        (the setpoint weights b, c change only the reference path, not the loop). States: [sum of e*h up to k-1,
        d filter at k-1, e at k-1].
        """
        g, h, a, b = self.g, self.dt_s, self._a, self._b
        A = np.array([[1.0, 0.0, 0.0], [0.0, a, -b], [0.0, 0.0, 0.0]])
        B = np.array([[h], [b], [1.0]])
        # S_k = s_{k-1} + h e_k ; d_k = a d_{k-1} + b (e_k - e_{k-1})
        C = np.column_stack([g.ki, g.kd * a, -g.kd * b])
        D = (g.kp + g.ki * h + g.kd * b).reshape(4, 1)
        return A, B, C, D
