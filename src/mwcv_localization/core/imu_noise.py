"""IMU noise as users give it, and IMU spike screening (issue 15 items 3 and 4). No rclpy.

**Noise density used by the filter** (:class:`ImuNoise`): per sensor (gyro, accelerometer) the
*largest* of

1. the configured density (``gyro_noise_density`` / ``accel_noise_density``; the defaults are a
   consumer-MEMS-in-a-car budget, docs/fusion.md "IMU parameters from a datasheet"),
2. the density the ``sensor_msgs/Imu`` message states (:func:`density_from_covariance`), and
3. the density measured while the vehicle stands (engine vibration: tens of times a datasheet's
   white noise), :meth:`ImuNoise.observe_standstill`, and
4. the density measured while it moves, from the Hadamard variance of 0.1 s means
   (:meth:`ImuNoise.observe_motion`): a moving start has no standstill, and a filter that
   drove on the datasheet noise until the first stop had locked its x/y gyro biases 1e-3
   rad/s off with a 1e-4 sigma in 20 s (heading-error drive of issue 15, 30 s outages 85 m).

Decision: the largest, never the message alone. Drivers fill the covariance from the datasheet
(white noise of a sensor on a bench); in a car the effective noise (vibration, scale factor,
g-sensitivity, coning) is far above it, and an ESKF whose ``Q`` is too small trusts its own
prediction too much: it gates out good fixes and diverges (the unseen drive of issue 15). A too
large ``Q`` only costs some accuracy in outages. Set ``imu_noise_source: parameter`` to use the
configured densities alone.

**Covariance conventions** (REP-145 / sensor_msgs/Imu): element 0 equal to -1: the field is
not provided; all zeros: unknown; a positive diagonal: the per-sample variance of the reading
``sigma_d^2``, turned into a density with the measured sample interval ``dt``:
``N = sigma_d sqrt(dt)`` (a sample is the mean over ``dt``; Kalibr "IMU Noise Model").

**Spikes** (:class:`SpikeScreen`): a Kalman filter cannot reject a bad *input*: a 5 rad/s gyro
spike is integrated into the attitude before any GNSS update can object (fusion-robustness.md
d4). A sample whose gyro (accelerometer) reading jumps by more than ``imu_spike_gyro_radps``
(``imu_spike_accel_mps2``) on any axis from the last accepted sample is replaced by that sample
(the time step is kept) and counted. A car body cannot change its rate by 1 rad/s in one 10 ms
sample (100 rad/s^2), so genuine motion is never screened; a genuine step that persists for
``imu_spike_max_run`` samples is accepted as the new level (a screen that cannot lock out).
"""
from __future__ import annotations

import logging
import math

import numpy as np

LOG = logging.getLogger("mwcv_localization.fusion")


def density_from_covariance(cov, dt_s: float) -> float | None:
    """Noise density [unit/sqrt(Hz)] stated by an ``sensor_msgs/Imu`` covariance (9 values).

    Returns None for "not provided" (element 0 is -1), "unknown" (all zeros), a non-finite or
    non-positive diagonal, or no sample interval yet. Otherwise ``sqrt(max diag * dt)``: the
    largest axis (one density per sensor in the filter, the conservative one).

    >>> round(density_from_covariance([1e-4, 0, 0, 0, 1e-4, 0, 0, 0, 4e-4], 0.01), 6)
    0.002
    >>> density_from_covariance([-1.0] + [0.0] * 8, 0.01) is None
    True
    """
    if cov is None or dt_s is None or not dt_s > 0.0:
        return None
    c0, c4, c8 = float(cov[0]), float(cov[4]), float(cov[8])
    if c0 == -1.0:
        return None
    if not (math.isfinite(c0) and math.isfinite(c4) and math.isfinite(c8)):
        return None
    m = max(c0, c4, c8)
    if not m > 0.0 or min(c0, c4, c8) < 0.0:
        return None
    return math.sqrt(m * dt_s)


class ImuNoise:
    """The noise densities the filter uses (module docstring): configured, message, standstill.

    ``gyro`` / ``accel`` are the current effective densities; :attr:`version` increases when
    they change (the filter rebuilds its continuous ``Q`` then, not per sample).
    """

    def __init__(self, gyro_density: float, accel_density: float, use_message: bool = True,
                 use_standstill: bool = True, use_motion: bool = True) -> None:
        self.cfg = (float(gyro_density), float(accel_density))
        self.msg = [0.0, 0.0]
        self.still = [0.0, 0.0]  # running mean of the standstill variances -> density
        self._still_var_sum = [0.0, 0.0]
        self._still_windows = 0
        self.motion = [0.0, 0.0]  # running mean of the in-motion estimates -> density
        self._motion_var_sum = [0.0, 0.0]
        self._motion_windows = 0
        self.use_message = use_message
        self.use_standstill = use_standstill
        self.use_motion = use_motion and use_standstill
        self.version = 0
        self.gyro, self.accel = self.cfg
        self._logged: set[str] = set()
        self._last_cov: tuple | None = None
        self._n_msg = 0

    @property
    def scatter(self) -> tuple[float, float]:
        """Densities for tests on the per-sample scatter (the standstill detector, the ZARU's
        window means): configured, message, standstill, never the in-motion estimate, which
        measures only what integrates and on a real drive includes the body's own 1-5 Hz motion
        (comma2k19: with it the detector's scatter test said "still" 408 times on the highway,
        each vetoed by the speed guard)."""
        return (max(self.cfg[0], self.msg[0], self.still[0]),
                max(self.cfg[1], self.msg[1], self.still[1]))

    def _refresh(self) -> None:
        g = max(self.cfg[0], self.msg[0], self.still[0], self.motion[0])
        a = max(self.cfg[1], self.msg[1], self.still[1], self.motion[1])
        if g != self.gyro or a != self.accel:
            self.gyro, self.accel = g, a
            self.version += 1

    def observe_message(self, gyro_cov, accel_cov, dt_s: float) -> None:
        """The covariances of one ``sensor_msgs/Imu`` (9 values each, or None)."""
        if not self.use_message or (gyro_cov is None and accel_cov is None):
            return
        self._n_msg += 1
        if self._n_msg % 100 != 1:  # drivers send constants: look once per 100 messages
            return
        key = (tuple(gyro_cov) if gyro_cov is not None else None,
               tuple(accel_cov) if accel_cov is not None else None, round(dt_s, 4))
        if key == self._last_cov:  # the usual case: the same constants in every message
            return
        self._last_cov = key
        for i, cov in enumerate((gyro_cov, accel_cov)):
            d = density_from_covariance(cov, dt_s)
            if d is not None:
                self.msg[i] = d
        self._refresh()
        self._log_once("msg", "IMU message covariances: gyro %.2e rad/s/sqrt(Hz), accel %.2e "
                       "m/s^2/sqrt(Hz) (configured %.2e, %.2e; the filter uses the larger)",
                       self.msg[0], self.msg[1], *self.cfg)

    def observe_standstill(self, w_b: np.ndarray, f_b: np.ndarray, dt_s: float) -> None:
        """A window of raw samples (N, 3) taken while the vehicle stood: its scatter is the
        noise in situ (engine vibration included). Running mean of the windows' variances."""
        if not self.use_standstill or len(w_b) < 10 or not dt_s > 0.0:
            return
        vg = float(np.max(np.var(w_b, axis=0)))
        va = float(np.max(np.var(f_b, axis=0)))
        if not (math.isfinite(vg) and math.isfinite(va)):
            return
        self._still_windows += 1
        n = self._still_windows
        self._still_var_sum[0] += vg
        self._still_var_sum[1] += va
        self.still = [math.sqrt(self._still_var_sum[0] / n * dt_s),
                      math.sqrt(self._still_var_sum[1] / n * dt_s)]
        self._refresh()
        if self.still[0] > self.cfg[0] or self.still[1] > self.cfg[1]:
            self._log_once("still", "IMU noise at standstill (vibration): gyro %.2e rad/s/sqrt(Hz)"
                           ", accel %.2e m/s^2/sqrt(Hz), above the configured %.2e, %.2e: used",
                           self.still[0], self.still[1], *self.cfg)

    def observe_motion(self, w_b: np.ndarray, f_b: np.ndarray, dt_s: float,
                       tau_s: float = 0.1) -> None:
        """A window of raw samples (N, 3) taken at any time, moving or not: the noise that
        integrates into attitude and velocity, from the Hadamard variance of ``tau_s`` means,
        ``H(tau) = E[(m[k+2] - 2 m[k+1] + m[k])^2] / 6``, density ``sqrt(H tau)`` (exact for
        white noise: ``N^2 / tau``). A car's own motion adds nothing measurable (the second
        difference removes constant angular and linear accelerations over 0.3 s), and engine
        vibration at tens of Hz counts only by what is left of it in a 0.1 s mean (a 27 Hz
        sinusoid: ~0.1 of its amplitude), as it should: a sinusoid integrates to a bounded
        oscillation, not a random walk. Largest axis of the running means over the windows, like
        :meth:`observe_standstill` (whose full per-sample scatter is larger and wins once the
        vehicle has stood)."""
        m = max(1, int(round(tau_s / dt_s))) if dt_s > 0.0 else 0
        k = len(w_b) // m if m else 0
        if not self.use_motion or k < 3:
            return
        tau = m * dt_s
        hv = []
        for x in (w_b, f_b):
            mean = np.asarray(x[:k * m]).reshape(k, m, 3).mean(axis=1)
            d2 = mean[2:] - 2.0 * mean[1:-1] + mean[:-2]
            hv.append(np.mean(d2 * d2, axis=0) / 6.0)  # per axis
        if not (np.all(np.isfinite(hv[0])) and np.all(np.isfinite(hv[1]))):
            return
        self._motion_windows += 1
        n = self._motion_windows
        self._motion_var_sum[0] = self._motion_var_sum[0] + hv[0]
        self._motion_var_sum[1] = self._motion_var_sum[1] + hv[1]
        # the largest axis of the running means (a window has only a few differences: the
        # largest axis of each window would be biased up by ~40 %)
        g = math.sqrt(float(np.max(self._motion_var_sum[0])) / n * tau)
        a = math.sqrt(float(np.max(self._motion_var_sum[1])) / n * tau)
        # rebuild Q (version) only on a change of more than 10 %: not on every window
        if abs(g - self.motion[0]) > 0.1 * self.motion[0] or \
                abs(a - self.motion[1]) > 0.1 * self.motion[1]:
            self.motion = [g, a]
            self._refresh()
        if self.motion[0] > self.cfg[0] or self.motion[1] > self.cfg[1]:
            self._log_once("motion", "IMU noise in motion (vibration, Hadamard variance at "
                           "0.1 s): gyro %.2e rad/s/sqrt(Hz), accel %.2e m/s^2/sqrt(Hz), above "
                           "the configured %.2e, %.2e: used", self.motion[0], self.motion[1],
                           *self.cfg)

    def inflate(self, factor: float) -> None:
        """Scale both effective densities by ``factor`` (> 1): the fix innovations said the
        filter is over-confident (:mod:`.divergence`, windowed NIS) and no standstill showed
        the in-situ noise (a moving start in a vibrating car). Kept for the rest of the run."""
        f = min(max(float(factor), 1.0), 10.0)
        self.cfg = (self.cfg[0] * f, self.cfg[1] * f)
        self._refresh()
        LOG.info("IMU noise inflated x%.1f after an inconsistent fix window: %s", f,
                 self.describe())

    def _log_once(self, key: str, fmt: str, *args) -> None:
        if key not in self._logged:
            self._logged.add(key)
            LOG.info(fmt, *args)

    def describe(self) -> str:
        return f"imu noise gyro {self.gyro:.2e} accel {self.accel:.2e}"


class SpikeScreen:
    """Replace single-sample IMU spikes by the last accepted sample (module docstring)."""

    def __init__(self, gyro_jump: float, accel_jump: float, max_run: int = 3) -> None:
        self.gyro_jump = float(gyro_jump)
        self.accel_jump = float(accel_jump)
        self.max_run = int(max_run)
        self.rejected = 0
        self._run = 0
        self._w: np.ndarray | None = None
        self._f: np.ndarray | None = None
        self._wl: list | None = None  # the same as floats (screen_lists)
        self._fl: list | None = None

    def screen(self, w: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """``(w, f, replaced)``: the sample to integrate and whether it was a spike."""
        w0, f0 = self._w, self._f
        if w0 is not None and self._run < self.max_run:
            a, b, c = (w - w0).tolist()  # python floats: cheaper than numpy scalars per sample
            d, e, g = (f - f0).tolist()
            gj, aj = self.gyro_jump, self.accel_jump
            if (a > gj or -a > gj or b > gj or -b > gj or c > gj or -c > gj
                    or d > aj or -d > aj or e > aj or -e > aj or g > aj or -g > aj):
                self._run += 1
                self.rejected += 1
                return w0, f0, True
        self._run = 0
        self._w, self._f = w, f
        self._wl = self._fl = None
        return w, f, False

    def screen_lists(self, w: np.ndarray, f: np.ndarray, wl: list, fl: list
                     ) -> tuple[np.ndarray, np.ndarray, list, list, bool]:
        """:meth:`screen` of a sample given also as floats (``wl``, ``fl``: ``w.tolist()``,
        ``f.tolist()``): the same six differences on floats (bit for bit numpy's), and the
        sample kept returned in both forms (the fusion core's IMU step, issue 18: two numpy
        subtractions and conversions fewer per sample)."""
        w0 = self._w
        if w0 is not None and self._run < self.max_run:
            if self._wl is None:  # kept by screen()
                self._wl, self._fl = w0.tolist(), self._f.tolist()
            (a0, b0, c0), (d0, e0, g0) = self._wl, self._fl
            a, b, c = wl[0] - a0, wl[1] - b0, wl[2] - c0
            d, e, g = fl[0] - d0, fl[1] - e0, fl[2] - g0
            gj, aj = self.gyro_jump, self.accel_jump
            if (a > gj or -a > gj or b > gj or -b > gj or c > gj or -c > gj
                    or d > aj or -d > aj or e > aj or -e > aj or g > aj or -g > aj):
                self._run += 1
                self.rejected += 1
                return w0, self._f, self._wl, self._fl, True
        self._run = 0
        self._w, self._f, self._wl, self._fl = w, f, wl, fl
        return w, f, wl, fl, False
