"""A limit-aware heading controller: one virtual command allocated across the four wheels.

Beyond the thesis (whose designs assume unlimited commands). The heading is steered by a single
*virtual* command v [deg] - the steady heading change asked for - which an allocator turns
into the four wheel commands with ``sum_i G_i(0) u_i = v`` (DC gains of thesis Sec. 7.5):

* **min-max allocation** (default): the solution of ``g . u = v`` with the smallest largest
  command, ``u = sign(g) v / ||g||_1``. All four wheels reach the limit U together exactly when
  |v| = ||g||_1 U = 12.94 deg * U, the most heading the plant can hold; clipping v to that reach
  therefore keeps every |u_i| <= U **by construction**, and no redistribution is needed.
* **pinv allocation with redistribution** (option): least-squares ``u = g v / ||g||^2``; when a
  wheel would exceed U it is fixed at the limit and the rest of v is re-allocated to the free
  wheels (cascaded generalised inverse), up to the same reach.

The virtual loop sees ``G_v(s) = sum_i a_i G_i(s)`` (a = allocation vector), with DC gain 1.
The right-half-plane zero of G_R2 (+0.163 rad/s) does not survive the sum: with min-max
allocation all seven zeros of G_v lie in the left half plane (min. |Re| 0.11 rad/s, checked in
the tests on the polynomial algebra), so the virtual loop has no non-minimum-phase limit on its
bandwidth. The RHP zero still makes R2 turn the vehicle the wrong way first
(its high-frequency gain has the opposite sign of its DC gain), which slows every transient:
R2's share of v therefore passes a first-order lag (``r2_lag_s``, default 2 s), so R2 helps
in the steady state and stays out of the fast part (limited 25 deg step: rise 0.73 -> 0.46 s).
The lagged command is a convex combination of past clipped v, so |u_R2| <= U still holds by
construction. A PI(D) on G_v with conditional-integration anti-windup on the reach-clipped v
(integration stops while v is at the reach and the error pushes further) completes the design.

Derivative on the measurement with a first-order filter, backward Euler, like
:class:`~mwcv_heading_ctrl.core.pid.PidBank`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mwcv_msgs_py.plant_model import PlantModel

ALLOCATIONS = ("minmax", "pinv")


def allocation_vector(g: np.ndarray, method: str = "minmax") -> np.ndarray:
    """The linear allocation a (u = a v, g . a = 1) of ``method`` for DC gains ``g``."""
    g = np.asarray(g, float).reshape(-1)
    if not np.all(np.isfinite(g)) or not np.any(g != 0):
        raise ValueError(f"DC gains must be finite and not all zero, got {g}")
    if method == "minmax":
        return np.sign(g) / np.sum(np.abs(g))
    if method == "pinv":
        return g / np.dot(g, g)
    raise ValueError(f"allocation method must be one of {ALLOCATIONS}, got '{method}'")


def allocate(v: float, g: np.ndarray, limit: float, method: str = "minmax") -> tuple[np.ndarray, float]:
    """Wheel commands for virtual command ``v`` within ``|u_i| <= limit``; returns (u, g . u).

    ``v`` beyond the reach ``||g||_1 limit`` is clipped to it (every wheel at its limit with the
    sign of its DC gain). For 'pinv', wheels that would exceed the limit are fixed there and the
    remainder is re-allocated by least squares to the free wheels.
    """
    g = np.asarray(g, float).reshape(-1)
    reach = float(np.sum(np.abs(g)) * limit)
    v = float(np.clip(v, -reach, reach))
    if method == "minmax":
        u = allocation_vector(g, "minmax") * v
        return np.clip(u, -limit, limit), float(g @ np.clip(u, -limit, limit))
    if method != "pinv":
        raise ValueError(f"allocation method must be one of {ALLOCATIONS}, got '{method}'")
    u = np.zeros_like(g)
    free = g != 0
    rest = v
    for _ in range(g.size):
        gf = g[free]
        if not gf.size:
            break
        uf = gf * rest / np.dot(gf, gf)
        over = np.abs(uf) > limit * (1 + 1e-12)
        if not np.any(over):
            u[free] = uf
            break
        idx = np.flatnonzero(free)[over]
        u[idx] = np.sign(uf[over]) * limit
        free[idx] = False
        rest = v - g[~free] @ u[~free]
    return u, float(g @ u)


@dataclass
class AllocGains:
    """Virtual-loop PID gains (per degree of heading error, virtual command in deg)."""

    kp: float = 15.0
    ki: float = 15.0
    kd: float = 0.0
    tf_s: float = 0.05  # derivative filter time constant [s]
    method: str = "minmax"
    r2_lag_s: float = 0.0  # R2's share of v passes a first-order lag of this time constant [s]

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0.0):
                raise ValueError(f"alloc gain {name} must be finite and >= 0, got {v}")
        if not (self.tf_s > 0.0 and np.isfinite(self.tf_s)):
            raise ValueError(f"alloc derivative filter tf_s must be > 0, got {self.tf_s}")
        if self.method not in ALLOCATIONS:
            raise ValueError(f"allocation method must be one of {ALLOCATIONS}, got '{self.method}'")
        if not (np.isfinite(self.r2_lag_s) and self.r2_lag_s >= 0.0):
            raise ValueError(f"alloc r2_lag_s must be finite and >= 0, got {self.r2_lag_s}")


class AllocatedPid:
    """Virtual PID + allocation: the limit-aware four-wheel heading controller.

    Parameters
    ----------
    gains : AllocGains
    dt_s : float
        Sample time [s].
    limit : float
        Actuator limit per wheel (``inf``: none); the virtual command is clipped to the reach
        ``||g||_1 limit``.
    model : PlantModel
        Source of the DC gains g (thesis Sec. 7.5 by default).
    """

    def __init__(self, gains: AllocGains, dt_s: float, limit: float = np.inf, model: PlantModel | None = None) -> None:
        if not (np.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s must be positive and finite, got {dt_s}")
        if not limit > 0.0:
            raise ValueError(f"limit must be > 0 (inf for none), got {limit}")
        self.g_dc = (model or PlantModel()).dc_gains()
        self.gains = gains
        self.dt_s = float(dt_s)
        self.limit = float(limit)
        self.reach_deg = float(np.sum(np.abs(self.g_dc)) * limit)
        self.a = allocation_vector(self.g_dc, gains.method)
        self._al = gains.tf_s / (gains.tf_s + dt_s)
        self._be = 1.0 / (gains.tf_s + dt_s)
        # exact discretisation of the R2 lag 1/(tau s + 1) for a held input (0: no lag)
        self._lam = float(np.exp(-dt_s / gains.r2_lag_s)) if gains.r2_lag_s > 0 else 0.0
        self.reset()

    def reset(self) -> None:
        self.i_term = 0.0
        self.d_filt = 0.0
        self.prev_meas: float | None = None
        self.v = 0.0
        self.v_r2 = 0.0  # lagged virtual command for R2
        self.u = np.zeros(4)
        self.saturated = False

    def reset_bumpless(self, u_applied, ref_deg: float, meas_deg: float) -> None:
        """Continue from ``u_applied``: the virtual command that gives it becomes the controller's.

        Without the R2 lag that is its DC effect g . u. With it, R2's command is the lag's state,
        not ``a_2 v``, so g . u is ``v + g_2 a_2 (v_r2 - v)``: on a turn (v_r2 behind v by several
        deg) the restart then moved R1, L1, L2 by ``a_i g_2 a_2 (v_r2 - v)``, 0.15 units on a
        8 deg/s ramp (issue 16; tests/unit/heading_ctrl/test_allocation.py). So v is taken from the
        three other wheels, ``sum_i!=2 g_i u_i / sum_i!=2 g_i a_i`` (exact for the min-max
        allocation and an unsaturated 'pinv'), and R2's lag state from R2's command.
        """
        u_applied = np.asarray(u_applied, float).reshape(4)
        v0 = float(self.g_dc @ u_applied)
        if self._lam:
            others = np.arange(4) != 1
            den = float(self.g_dc[others] @ self.a[others])
            if den:
                v0 = float(self.g_dc[others] @ u_applied[others]) / den
        self.d_filt = 0.0
        self.prev_meas = float(meas_deg)
        self.i_term = v0 - self.gains.kp * (ref_deg - meas_deg)
        self.v = v0
        self.v_r2 = float(u_applied[1]) / self.a[1] if self.a[1] else v0
        self.u = np.asarray(u_applied, float).reshape(4).copy()

    def step(self, ref_deg: float, meas_deg: float) -> np.ndarray:
        g, h = self.gains, self.dt_s
        e = ref_deg - meas_deg
        if self.prev_meas is None:
            self.prev_meas = meas_deg
        self.d_filt = self._al * self.d_filt + self._be * (self.prev_meas - meas_deg)
        self.prev_meas = meas_deg
        di = g.ki * h * e
        v = g.kp * e + self.i_term + di + g.kd * self.d_filt
        vs = float(np.clip(v, -self.reach_deg, self.reach_deg))
        if not (vs != v and np.sign(di) == np.sign(v)):  # conditional integration
            self.i_term += di
        u, _ = allocate(vs, self.g_dc, self.limit, g.method) if np.isfinite(self.limit) else (self.a * vs, vs)
        if self._lam:
            # R2 gets the lagged command: a convex combination of past clipped v, so within reach
            self.v_r2 = self._lam * self.v_r2 + (1.0 - self._lam) * vs
            u = u.copy()
            u[1] = self.a[1] * self.v_r2
        self.saturated = vs != v
        self.v = vs
        self.u = u
        return u.copy()

    def linear_ss(self):
        """Discrete (A, B, C, D) from e to u of the unclipped controller (derivative on e).

        States [integral sum of e*h up to k-1, derivative filter at k-1, e at k-1, R2's lagged
        v at k-1]; the allocation is the output map ``a``.
        """
        g, h, al, be, lam = self.gains, self.dt_s, self._al, self._be, self._lam
        A = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, al, -be, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, lam]])
        B = np.array([[h], [be], [1.0], [0.0]])
        Cv = np.array([g.ki, g.kd * al, -g.kd * be, 0.0])
        Dv = g.kp + g.ki * h + g.kd * be
        # v_r2,k = lam z_k + (1 - lam) v_k is both R2's command / a_2 and the next state z_{k+1}
        A[3, :] += (1.0 - lam) * Cv
        B[3, 0] = (1.0 - lam) * Dv
        C = np.outer(self.a, Cv)
        D = (self.a * Dv).reshape(4, 1)
        C[1] = self.a[1] * (lam * np.eye(4)[3] + (1.0 - lam) * Cv)
        D[1, 0] = self.a[1] * (1.0 - lam) * Dv
        return A, B, C, D
