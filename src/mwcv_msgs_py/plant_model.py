"""The identified ROMWCV heading plant (thesis ch.7), as an exact discrete state-space model.

Decision (issue 19): the identified vehicle model is a foundation module, not part of the
simulator, because both the controllers' design (``mwcv_heading_ctrl.core``) and the simulator
(``mwcv_sim``) are built on it; each imports it downward and neither imports the other.

Thesis Sec. 7.5 identifies the scaled vehicle as a MISO model from the four front-wheel
steering commands to the heading angle::

    psi(s) = G_R1(s) u_R1 + G_R2(s) u_R2 + G_L1(s) u_L1 + G_L2(s) u_L2

Decisions where the thesis is silent (see also docs/sim.md, "The plant model"):

* Output unit: degrees. The heading was measured with a CMPS11 compass, which reports degrees,
  and the controller gains of Table 8-1 only give sensible loops in degrees.
* Input unit: the thesis calls it "PWM" without a scale. Commands are dimensionless here and
  each is clipped at ``actuator_limit`` (a parameter). At a limit U the plant can hold at most
  ``sum |G_i(0)| * U`` = 12.94 deg * U of heading, so the thesis's 25 deg step needs U >= 1.93;
  the default limit 3.0 holds 38.8 deg.
* The identified model is a *static* map from steering to heading (each G_i has a finite DC
  gain): heading returns to its initial value when the commands return to zero. The heading is
  therefore relative to the initial yaw: ``yaw = yaw0 + psi``.
* G_R2 has a right-half-plane zero at s = +1.158/7.118 = 0.163 rad/s (non-minimum phase).

The realisation is block-diagonal (one controllable-canonical block per wheel, the form
``scipy.signal.tf2ss`` returns), discretised with an exact zero-order hold (the matrix
exponential of the augmented ``[[A, B], [0, 0]] dt``, as ``scipy.signal.cont2discrete`` does),
so a held command gives the exact continuous response at the sample instants.

Decision (issue 18): both are written out over ``scipy.linalg.expm`` instead of calling
``scipy.signal``, because importing ``scipy.signal`` pulls in ``scipy.stats``, ``optimize``,
``interpolate``, ... : 1.2-1.9 s more CPU at every start of a process that builds the plant
(the plant node, each test worker), against 0.3 s for ``scipy.linalg``
(``python -X importtime -c "import mwcv_sim.plant_node"``); ``tests/unit/msgs_py/test_plant_model.py``
checks both against ``scipy.signal``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import math

import numpy as np
from scipy.linalg import expm

from .contract import WHEELS  # the wheel order of the message contract

#: Thesis Sec. 7.5, TF models (numerator, denominator) in descending powers of s.
THESIS_TFS: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {
    "r1": ((-3.453, -0.6946), (1.0, 0.1762, 0.1323)),
    "r2": ((-7.118, 1.158), (1.0, 0.388, 0.3099)),
    "l1": ((5.76, 0.1182), (1.0, 0.2714, 0.1083)),
    "l2": ((7.382, 0.8258), (1.0, 0.5481, 0.2887)),
}


def _check_tf(name: str, num, den) -> tuple[np.ndarray, np.ndarray]:
    num = np.atleast_1d(np.asarray(num, dtype=float))
    den = np.atleast_1d(np.asarray(den, dtype=float))
    if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
        raise ValueError(f"transfer function {name}: coefficients must be finite, got {num}/{den}")
    if den.size < 1 or den[0] == 0.0:
        raise ValueError(f"transfer function {name}: leading denominator coefficient must be non-zero")
    if np.trim_zeros(num, "f").size >= den.size:
        raise ValueError(f"transfer function {name}: must be strictly proper "
                         f"(numerator order {num.size - 1} < denominator order {den.size - 1})")
    if np.any(np.roots(den).real >= 0.0):
        raise ValueError(f"transfer function {name}: plant poles must be stable, got {np.roots(den)}")
    return num, den


def tf2ss(num, den) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Controllable canonical realisation (A, B, C, D) of a proper SISO num/den, the form
    ``scipy.signal.tf2ss`` gives: A's first row -den[1:]/den[0], ones on the subdiagonal,
    B = e1, D the direct term of the division."""
    num = np.atleast_1d(np.asarray(num, dtype=float))
    den = np.atleast_1d(np.asarray(den, dtype=float))
    num, den = num / den[0], den / den[0]
    n = den.size - 1
    num = np.concatenate([np.zeros(den.size - num.size), num])  # same length as den
    d = num[0]
    if n == 0:
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[d]])
    A = np.zeros((n, n))
    A[0, :] = -den[1:]
    A[1:, :-1] = np.eye(n - 1)
    B = np.zeros((n, 1))
    B[0, 0] = 1.0
    C = (num[1:] - d * den[1:]).reshape(1, n)
    return A, B, C, np.array([[d]])


def zoh(A: np.ndarray, B: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation: expm([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]]."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * dt_s)
    return E[:n, :n], E[:n, n:]


@dataclass
class PlantModel:
    """Continuous MISO model: four SISO transfer functions summed into the heading [deg]."""

    tfs: dict[str, tuple[np.ndarray, np.ndarray]] = field(
        default_factory=lambda: {k: (np.array(n), np.array(d)) for k, (n, d) in THESIS_TFS.items()})

    def __post_init__(self) -> None:
        missing = set(WHEELS) - set(self.tfs)
        if missing:
            raise ValueError(f"plant model: missing transfer functions for {sorted(missing)}")
        self.tfs = {k: _check_tf(k, *self.tfs[k]) for k in WHEELS}

    def dc_gains(self) -> np.ndarray:
        """G_i(0) for R1 R2 L1 L2 [deg per command unit]."""
        return np.array([self.tfs[k][0][-1] / self.tfs[k][1][-1] for k in WHEELS])

    def max_holdable_heading_deg(self, actuator_limit: float) -> float:
        """Largest steady heading change reachable with |u_i| <= limit: sum |G_i(0)| * limit."""
        return float(np.sum(np.abs(self.dc_gains())) * actuator_limit)

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Block-diagonal continuous (A, B, C); 4 inputs, heading [deg] output, D = 0."""
        blocks = [tf2ss(*self.tfs[k]) for k in WHEELS]
        n = sum(b[0].shape[0] for b in blocks)
        A = np.zeros((n, n))
        B = np.zeros((n, 4))
        C = np.zeros((1, n))
        i = 0
        for j, (a, b, c, _d) in enumerate(blocks):
            m = a.shape[0]
            A[i:i + m, i:i + m] = a
            B[i:i + m, j] = b[:, 0]
            C[0, i:i + m] = c[0]
            i += m
        return A, B, C

    def discretize(self, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact zero-order-hold discretisation (Ad, Bd, C) at sample time dt_s."""
        if not (np.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s must be a positive finite number, got {dt_s}")
        A, B, C = self.state_space()
        Ad, Bd = zoh(A, B, dt_s)
        return Ad, Bd, C


class HeadingPlant:
    """Discrete-time simulation of the ROMWCV heading and planar pose.

    Parameters
    ----------
    model : PlantModel
        The four transfer functions.
    dt_s : float
        Integration step [s]; commands are held constant over a step (ZOH).
    actuator_limit : float
        Each command is clipped to [-limit, limit] [plant input unit]; ``inf`` for none.
    speed_mps : float
        Initial forward speed of the kinematics [m/s]; constant unless a speed setpoint is given.
    x0_m, y0_m, yaw0_rad : float
        Initial pose in the ENU map frame.
    max_accel_mps2 : float
        Acceleration and braking limit towards ``speed_setpoint_mps`` [m/s^2] (``inf``: a step).

    Attributes
    ----------
    speed_setpoint_mps : float or None
        Forward speed the vehicle drives towards, at most ``max_accel_mps2`` per second
        (``None``: the speed stays as it is). The heading model (ch.7) is identified at one
        speed and is used unchanged at every speed: the thesis has no speed dependence.

    Notes
    -----
    Heading: ``yaw = yaw0 + psi_deg * pi / 180`` with ``psi`` the TF output. The kinematics
    integrate ``x' = U cos(yaw)``, ``y' = U sin(yaw)`` exactly over a step for the yaw-rate
    at the step (a circular arc), so the pose is consistent with the heading samples.
    """

    def __init__(self, model: PlantModel | None = None, dt_s: float = 0.005,
                 actuator_limit: float = 3.0, speed_mps: float = 1.5,
                 x0_m: float = 0.0, y0_m: float = 0.0, yaw0_rad: float = 0.0,
                 max_accel_mps2: float = math.inf) -> None:
        if not max_accel_mps2 > 0.0:
            raise ValueError(f"max_accel_mps2 must be > 0 (inf for none), got {max_accel_mps2}")
        if not actuator_limit > 0.0:
            raise ValueError(f"actuator_limit must be > 0 (inf for none), got {actuator_limit}")
        if not (np.isfinite(speed_mps) and speed_mps >= 0.0):
            raise ValueError(f"speed_mps must be finite and >= 0, got {speed_mps}")
        self.model = model or PlantModel()
        self.dt_s = float(dt_s)
        self.actuator_limit = float(actuator_limit)
        self.speed_mps = float(speed_mps)
        self.max_accel_mps2 = float(max_accel_mps2)
        self.speed_setpoint_mps: float | None = None
        self._A, self._B, self._C = self.model.state_space()
        self.Ad, self.Bd, self.C = self.model.discretize(self.dt_s)
        self._CA = self._C @ self._A
        self._CB = self._C @ self._B
        self.yaw0_rad = float(yaw0_rad)
        self.reset(x0_m, y0_m)

    def reset(self, x0_m: float = 0.0, y0_m: float = 0.0) -> None:
        self.x = np.zeros(self.Ad.shape[0])
        self.t_s = 0.0
        self.pos = np.array([x0_m, y0_m], dtype=float)
        self.u = np.zeros(4)

    def clip(self, u) -> tuple[np.ndarray, bool]:
        """Clip a 4-vector of commands to the actuator limit; non-finite entries become 0."""
        # control-rate hot path (issue 9): four Python floats instead of five numpy calls
        lim = self.actuator_limit
        vals = np.asarray(u, dtype=float).reshape(4).tolist()
        out, sat = [], False
        for v in vals:
            if not math.isfinite(v):
                v = 0.0
            if v > lim:
                v, sat = lim, True
            elif v < -lim:
                v, sat = -lim, True
            out.append(v)
        return np.array(out), sat

    @property
    def heading_deg(self) -> float:
        """Heading change from the initial yaw, the TF output [deg]."""
        return float(self.C[0].dot(self.x))

    @property
    def yaw_rad(self) -> float:
        return self.yaw0_rad + math.radians(self.heading_deg)

    @property
    def yaw_rate_radps(self) -> float:
        """d(yaw)/dt at the current state and held command [rad/s] (C A x + C B u)."""
        return math.radians(float(self._CA[0].dot(self.x)) + float(self._CB[0].dot(self.u)))

    def step(self, u) -> float:
        """Advance one step with commands ``u`` (R1 R2 L1 L2) held; returns the new yaw [rad]."""
        self.u, _ = self.clip(u)
        yaw_a = self.yaw_rad
        self.x = self.Ad @ self.x + self.Bd @ self.u
        yaw_b = self.yaw_rad
        # Exact arc for a constant yaw rate over the step (chord of the circle).
        dyaw = yaw_b - yaw_a
        h = self.dt_s
        U = self.speed_mps
        if self.speed_setpoint_mps is not None and self.speed_setpoint_mps != U:
            dv = self.max_accel_mps2 * h
            self.speed_mps = min(max(self.speed_setpoint_mps, U - dv), U + dv)
            U = 0.5 * (U + self.speed_mps)  # constant acceleration over the step: mean speed
        if abs(dyaw) < 1e-9:
            ym = 0.5 * (yaw_a + yaw_b)
            self.pos += (U * h * math.cos(ym), U * h * math.sin(ym))
        else:
            R = U * h / dyaw
            self.pos += (R * (math.sin(yaw_b) - math.sin(yaw_a)), R * (math.cos(yaw_a) - math.cos(yaw_b)))
        self.t_s += h
        return yaw_b

    def simulate(self, U: np.ndarray) -> np.ndarray:
        """Heading [deg] after each of the rows of ``U`` (N x 4), from the current state."""
        out = np.empty(len(U))
        for k, u in enumerate(U):
            self.step(u)
            out[k] = self.heading_deg
        return out
