"""The measured heading at a control instant, predicted through a short gap of the input (issue 16/18).

Measured cause (mission bags, ``docs/controllers.md``): under load the fusion's ``/odometry/local``
stalls for 50-150 ms and then arrives in a burst, or loses outputs. Computing only on arrival, the
controller then stepped once over the whole gap, with the reference taken at the arrival time but
the heading at its (older) stamp: the command stepped by the reference's motion over the delay
plus the loop's motion over the gap.

:class:`HeadingPredictor` gives the heading at any control instant ``t``:

* the last sample carried forward with its yaw rate, ``y + w * min(t - t_s, horizon)`` (constant
  rate: on the mission's odometry the raw twist rate predicted best, 0.07 deg RMS over 50 ms and
  0.18 deg over 100 ms, against 0.16 / 0.31 deg for holding the heading; a low-pass on the rate
  only added lag, measured);
* when the controller has already stepped past the last sample on such a prediction (the node's
  watchdog stepping through a gap) and a real sample arrives, the prediction error is not taken
  as a step: the heading the controller last used stays continuous and the difference decays with
  ``blend_s`` (the same exponential as the reference blend of :mod:`.trigger`). A difference larger
  than ``max_blend_rad`` is taken at once (the estimate was re-initialised, not mispredicted).

* with a :class:`CommandModel` (node: ``predict_model: true``, the default since issue 16's
  all-steps figure) the heading is carried with the identified plant model instead of a constant
  rate: ``y_s + psi_m(t) - psi_m(t_s)``, ``psi_m`` the ch.7 model's response to the commands the
  node has *published* (registered at their publish instant, when the plant starts applying
  them). Why: under load the fusion's output has gaps of 50-400 ms; a constant-rate prediction
  is open loop (the commands the controller issues in the gap have no effect on the heading it
  sees), so over more than ~50 ms a ringing loop was carried on (issue 16, 1x under load 10:
  34 jumps with 0.15 s). With the model the loop is closed in the gap on the model the
  controllers are designed for (the Smith predictor's idea, on the increments only: no state
  estimate, the measured sample anchors the level), so the watchdog can step through gaps up to
  the stale timeout. The constant-rate prediction stays for ``predict_model: false``.
* the blend back of a prediction error is rate limited too (``max_blend_rate``): the offset
  decays exponentially but never faster than that rate, so a late sample moves the heading the
  controller uses by at most ``max_blend_rate * dt`` per step (with alloc's kp 15 over the
  wheels' ||g||_1 = 12.94 deg per unit, 1.16 units per deg: 4 deg/s at 100 Hz is 0.046 units per
  step, a quarter of issue 16's 0.2).

Pure code, unit-tested (``tests/unit/heading_ctrl/test_predict.py``).
"""
from __future__ import annotations

import bisect
import math
from functools import lru_cache

import numpy as np
from scipy.linalg import expm

from mwcv_msgs_py.plant_model import PlantModel


class CommandModel:
    """The ch.7 plant model driven by the commands as published: ``psi_m(t)`` [deg] at any instant
    of the last ``history_s``.

    ``command(t_ns, u)``: the command ``u`` (4 wheels) applies from ``t_ns`` on (zero-order hold,
    exact: the state is advanced with ``expm`` of the continuous model over the real interval, so
    irregular publish instants are exact). ``psi(t_ns)``: the model's heading at ``t_ns`` (clamped to
    the history kept; beyond the newest command, that command held). Starts at rest: the absolute
    level does not matter, the predictor uses differences only.
    """

    def __init__(self, model: PlantModel | None = None, history_s: float = 1.0, limit: float = math.inf) -> None:
        A, B, C = (model or PlantModel()).state_space()
        self._A, self._B, self._C = A, B, C[0]
        self.limit = limit
        self.history_ns = int(history_s * 1e9)
        n, m = A.shape[0], B.shape[1]
        aug = np.zeros((n + m, n + m))
        aug[:n, :n], aug[:n, n:] = A, B

        @lru_cache(maxsize=None)
        def exact(h_us: int) -> tuple[np.ndarray, np.ndarray]:
            e = expm(aug * (h_us * 1e-6))
            return e[:n, :n], e[:n, n:]

        def phi_gamma(h_us: int) -> tuple[np.ndarray, np.ndarray]:
            # the interval split into whole milliseconds and the microseconds left, each from a
            # cache that fills once (x(a + b) = Phi(b) x(a) + Gamma(b) u: Phi(a + b) = Phi(b) Phi(a),
            # Gamma(a + b) = Phi(b) Gamma(a) + Gamma(b), exact to rounding). Keyed by the whole
            # microsecond interval the cache missed almost always (publish intervals scatter by
            # microseconds): one expm per call, 0.2-0.3 ms of the 0.65 ms the node took from a
            # heading to its command (issue 18 aim 3, docs/controllers.md)
            q, r = divmod(h_us, 1000)
            if not r or not q:
                return exact(h_us)
            pq, gq = exact(q * 1000)
            pr, gr = exact(r)
            return pr @ pq, pr @ gq + gr
        self._pg, self._pg_exact = phi_gamma, exact
        self._t: list[int] = []  # switch instants [ns]
        self._x: list[np.ndarray] = []  # state right after each switch
        self._u: list[np.ndarray] = []  # command held from each switch

    def _advance(self, k: int, t_ns: int) -> np.ndarray:
        h_us = max(0, (t_ns - self._t[k]) // 1000)
        phi, gam = self._pg(int(h_us))
        return phi @ self._x[k] + gam @ self._u[k]

    def command(self, t_ns: int, u) -> None:
        u = np.asarray(u, dtype=float).reshape(4)
        if not np.isfinite(u).all():
            u = np.nan_to_num(u)
        u = np.clip(u, -self.limit, self.limit)
        if not self._t:
            self._t, self._x, self._u = [t_ns], [np.zeros(self._A.shape[0])], [u]
            return
        if t_ns < self._t[-1]:  # a clock that went back: restart at rest
            self._t, self._x, self._u = [t_ns], [np.zeros(self._A.shape[0])], [u]
            return
        x = self._advance(len(self._t) - 1, t_ns)
        self._t.append(t_ns), self._x.append(x), self._u.append(u)
        while len(self._t) > 2 and self._t[1] < t_ns - self.history_ns:
            del self._t[0], self._x[0], self._u[0]

    def psi(self, t_ns: int) -> float:
        if not self._t:
            return 0.0
        k = max(bisect.bisect_right(self._t, t_ns) - 1, 0)
        t = max(t_ns, self._t[0])
        return float(self._C @ self._advance(k, t))


class HeadingPredictor:
    """Heading [rad, unwrapped by the caller] at a control instant from the newest sample.

    ``add(stamp_ns, yaw, rate, last_step_ns)``: a new sample; ``last_step_ns`` the instant of the
    controller's last step (None: none yet). ``at(t_ns, horizon_ns)``: the heading the controller
    uses at ``t_ns``, carried at most ``horizon_ns`` beyond the sample's stamp.
    """

    def __init__(self, blend_s: float, max_blend_rad: float, model: CommandModel | None = None,
                 max_blend_rate: float = math.inf) -> None:
        if not (blend_s >= 0.0 and math.isfinite(blend_s)):
            raise ValueError(f"prediction blend time constant must be >= 0 and finite, got {blend_s}")
        if not max_blend_rad >= 0.0:
            raise ValueError(f"largest blended prediction error must be >= 0, got {max_blend_rad}")
        if not max_blend_rate > 0.0:
            raise ValueError(f"prediction blend rate limit must be > 0 (inf for none), got {max_blend_rate}")
        self.tau_ns = blend_s * 1e9
        self.max_blend = max_blend_rad
        self.model = model
        self.max_rate_ns = max_blend_rate * 1e-9  # [rad per ns]
        self.stamp_ns: int | None = None
        self.yaw = 0.0
        self.rate = 0.0
        self._off0 = 0.0
        self._off_t = 0
        self._horizon_ns = 0  # horizon of the prediction the controller last used
        self.blended = 0  # samples whose prediction error was blended in (a count for diagnostics)

    def reset(self) -> None:
        """Forget the samples and the blend (non-finite input, a restart)."""
        self.stamp_ns = None
        self._off0 = 0.0

    def _raw(self, t_ns: int, horizon_ns: int) -> float:
        if self.model is not None:
            # the model also carries a sample back to an instant before its stamp (the steps of
            # headings missed before it: the node steps them on this instead of the held inputs)
            age = min(t_ns - self.stamp_ns, max(horizon_ns, 0))
            if not age:
                return self.yaw
            return self.yaw + math.radians(self.model.psi(self.stamp_ns + age) - self.model.psi(self.stamp_ns))
        age = min(max(t_ns - self.stamp_ns, 0), max(horizon_ns, 0))
        return self.yaw + self.rate * age * 1e-9

    def offset(self, t_ns: int) -> float:
        if not self._off0 or not self.tau_ns:
            return 0.0
        dt = max(t_ns - self._off_t, 0)
        # exponential decay, but never faster than the rate limit (max of the two magnitudes:
        # the slope of the result is bounded by the limit, see the module docstring)
        mag = max(abs(self._off0) * math.exp(-dt / self.tau_ns), abs(self._off0) - self.max_rate_ns * dt)
        return math.copysign(mag, self._off0)

    def at(self, t_ns: int, horizon_ns: int) -> float:
        if self.stamp_ns is None:
            raise ValueError("no heading sample yet")
        self._horizon_ns = horizon_ns  # the controller's last use: what a late sample is compared with
        return self._raw(t_ns, horizon_ns) + self.offset(t_ns)

    def add(self, stamp_ns: int, yaw: float, rate: float, last_step_ns: int | None) -> None:
        rate = rate if math.isfinite(rate) else 0.0
        ahead = (self.stamp_ns is not None and last_step_ns is not None and last_step_ns > self.stamp_ns
                 and self.tau_ns > 0.0 and math.isfinite(yaw))
        if ahead:
            # the controller ran ahead of the last sample on a prediction: keep the heading it used
            # at the later of its last step and the new stamp continuous, let the error decay
            t_star = max(stamp_ns, last_step_ns)
            before = self.at(t_star, self._horizon_ns)
            self.stamp_ns, self.yaw, self.rate = stamp_ns, yaw, rate
            err = before - self._raw(t_star, self._horizon_ns)
            if math.isfinite(err) and abs(err) <= self.max_blend:
                self._off0, self._off_t = err, t_star
                self.blended += 1
            else:
                self._off0 = 0.0
        else:
            self.stamp_ns, self.yaw, self.rate = stamp_ns, yaw, rate
