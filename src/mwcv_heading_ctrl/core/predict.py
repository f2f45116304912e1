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

Pure code, unit-tested (``tests/unit/test_heading_predict.py``).
"""
from __future__ import annotations

import math


class HeadingPredictor:
    """Heading [rad, unwrapped by the caller] at a control instant from the newest sample.

    ``add(stamp_ns, yaw, rate, last_step_ns)``: a new sample; ``last_step_ns`` the instant of the
    controller's last step (None: none yet). ``at(t_ns, horizon_ns)``: the heading the controller
    uses at ``t_ns``, carried at most ``horizon_ns`` beyond the sample's stamp.
    """

    def __init__(self, blend_s: float, max_blend_rad: float) -> None:
        if not (blend_s >= 0.0 and math.isfinite(blend_s)):
            raise ValueError(f"prediction blend time constant must be >= 0 and finite, got {blend_s}")
        if not max_blend_rad >= 0.0:
            raise ValueError(f"largest blended prediction error must be >= 0, got {max_blend_rad}")
        self.tau_ns = blend_s * 1e9
        self.max_blend = max_blend_rad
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
        age = min(max(t_ns - self.stamp_ns, 0), max(horizon_ns, 0))
        return self.yaw + self.rate * age * 1e-9

    def offset(self, t_ns: int) -> float:
        if not self._off0 or not self.tau_ns:
            return 0.0
        return self._off0 * math.exp(-max(t_ns - self._off_t, 0) / self.tau_ns)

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
