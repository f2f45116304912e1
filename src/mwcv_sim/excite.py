"""Record an identification experiment from the simulated plant, in process (no DDS).

The thesis's road test (Sec. 7.4) drove the scaled vehicle open loop, changing the heading
continuously, and logged the four wheel commands and the CMPS11 heading. This module does the
same on :class:`~mwcv_msgs_py.plant_model.HeadingPlant` with a designed excitation and writes a
rosbag2 (MCAP) bag through :class:`mwcv_msgs_py.bag.BagWriter`:

* ``/wheel_cmd`` (every command interval, the value held until the next one),
* ``/compass/heading`` (the CMPS11-like emulator at its rate),
* ``/ground_truth/odom`` (at ``truth_rate_hz``),
* with ``all_sensors`` also ``/imu/data``, ``/gnss/raw``, ``/gps/fix``, ``/gps/vel``.

Excitations (independent per wheel, so the four channels are separable as MISO):

* ``prbs`` - random binary signal +-amplitude, switching (with probability 1/2) every
  ``hold_s`` seconds;
* ``multisine`` - per wheel a sum of sines at interleaved frequencies between 0.01 and 0.5 Hz
  with random phases, scaled to the amplitude (crest factor not optimised).

Timing: the command stamped ``t_k`` is applied by the plant over ``[t_k, t_k+1)``; sensors
sample at the end of the plant steps (sim time ``j / rate_hz``). Everything depends only on
``seed`` (excitation stream ``[seed, 10]``, sensors as in the plant node).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import BagWriter
from mwcv_msgs_py.codec import bag_types

from mwcv_msgs_py.plant_model import THESIS_TFS, WHEELS, HeadingPlant, PlantModel
from .core.sensors import SENSOR_DEFAULTS, SensorSuite, truth_from_plant
from .msgs import odom_msg, sensor_messages, wheel_cmd_msg

STREAM_EXCITATION = 10
PLANT_KEYS = {"rate_hz", "actuator_limit", "speed_mps", "initial_x_m", "initial_y_m", "initial_yaw_rad",
              *(f"tf_{w}_{p}" for w in WHEELS for p in ("num", "den"))}
IGNORED_KEYS = {"publish_rate_hz", "publish_clock", "realtime_factor", "command_timeout_s", "use_sim_time"}


def excitation(kind: str, duration_s: float, cmd_ts_s: float, amplitude: float, hold_s: float,
               rng: np.random.Generator, lead_in_s: float = 2.0) -> np.ndarray:
    """Commands (N x 4) on the grid ``k * cmd_ts_s``; zero during the lead-in."""
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise ValueError(f"duration must be > 0 s, got {duration_s}")
    if not (math.isfinite(amplitude) and amplitude > 0.0):
        raise ValueError(f"amplitude must be > 0, got {amplitude}")
    if not lead_in_s >= 0.0:
        raise ValueError(f"lead-in must be >= 0 s, got {lead_in_s}")
    N = int(round(duration_s / cmd_ts_s))
    n_lead = int(round(lead_in_s / cmd_ts_s))
    t = np.arange(N) * cmd_ts_s
    U = np.zeros((N, 4))
    if kind == "prbs":
        n_hold = int(round(hold_s / cmd_ts_s))
        if n_hold < 1 or abs(n_hold * cmd_ts_s - hold_s) > 1e-9:
            raise ValueError(f"hold ({hold_s} s) must be a positive multiple of the command "
                             f"interval {cmd_ts_s} s")
        n_seg = -(-(N - n_lead) // n_hold)
        seg = amplitude * rng.choice([-1.0, 1.0], size=(max(n_seg, 0), 4))
        U[n_lead:] = np.repeat(seg, n_hold, axis=0)[:N - n_lead]
    elif kind == "multisine":
        f = np.linspace(0.01, 0.5, 40)
        for i in range(4):
            fi = f[i::4]
            ph = rng.uniform(0.0, 2.0 * math.pi, fi.size)
            s = np.sum(np.sin(2.0 * math.pi * fi[None, :] * (t[:, None] - t[n_lead]) + ph), axis=1)
            U[n_lead:, i] = amplitude * s[n_lead:] / np.max(np.abs(s[n_lead:]))
    else:
        raise ValueError(f"unknown excitation '{kind}' (prbs, multisine)")
    return U


def load_overrides(path: str | Path | None) -> dict[str, Any]:
    """``/**: ros__parameters:`` (or ``<node>: ros__parameters:``) of a plant params file."""
    if not path:
        return {}
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"params file {p} not found")
    data = yaml.safe_load(p.read_text()) or {}
    out: dict[str, Any] = {}
    for _node, body in data.items():
        if isinstance(body, dict) and "ros__parameters" in body:
            out.update(body["ros__parameters"] or {})
    unknown = set(out) - PLANT_KEYS - IGNORED_KEYS - set(SENSOR_DEFAULTS)
    if unknown:
        raise ValueError(f"params file {p}: unknown plant parameters {sorted(unknown)}")
    return out


def record_excitation(out: str | Path, duration_s: float = 600.0, seed: int = 0, kind: str = "prbs",
                      amplitude: float = 1.0, hold_s: float = 2.0, cmd_ts_s: float = 0.05,
                      lead_in_s: float = 2.0, overrides: dict | None = None,
                      all_sensors: bool = False, truth_rate_hz: float = 10.0) -> dict:
    """Run the plant open loop under an excitation and write the bag; returns a summary."""
    o = dict(overrides or {})
    rate_hz = float(o.get("rate_hz", 200.0))
    steps_per_cmd = int(round(cmd_ts_s * rate_hz))
    if steps_per_cmd < 1 or abs(steps_per_cmd / rate_hz - cmd_ts_s) > 1e-9:
        raise ValueError(f"command interval {cmd_ts_s} s must be a multiple of the plant step 1/{rate_hz:g} s")
    n_truth = int(round(rate_hz / truth_rate_hz))
    if n_truth < 1 or abs(n_truth * truth_rate_hz - rate_hz) > 1e-9 * rate_hz:
        raise ValueError(f"truth rate {truth_rate_hz} Hz must divide the plant rate {rate_hz:g} Hz")
    model = PlantModel({w: (o.get(f"tf_{w}_num", THESIS_TFS[w][0]), o.get(f"tf_{w}_den", THESIS_TFS[w][1]))
                        for w in WHEELS})
    limit = float(o.get("actuator_limit", 3.0))
    if amplitude > limit:
        raise ValueError(f"amplitude {amplitude} exceeds the actuator limit {limit} (the plant would clip)")
    plant = HeadingPlant(model, 1.0 / rate_hz, limit, float(o.get("speed_mps", 1.5)),
                         float(o.get("initial_x_m", 0.0)), float(o.get("initial_y_m", 0.0)),
                         float(o.get("initial_yaw_rad", 0.0)))
    sp = {k: v for k, v in o.items() if k in SENSOR_DEFAULTS}
    sp["seed"] = int(seed)
    if not all_sensors:
        sp.update(imu_enabled=False, gnss_enabled=False, compass_enabled=True)
    suite = SensorSuite(sp, rate_hz)
    U = excitation(kind, duration_s, cmd_ts_s, amplitude, hold_s,
                   np.random.default_rng([int(seed), STREAM_EXCITATION]), lead_in_s)
    T = bag_types
    step_ns = int(round(1e9 / rate_hz))
    topics = [C.WHEEL_CMD, C.COMPASS, C.GROUND_TRUTH]
    if all_sensors:
        topics += [t for t, on in ((C.IMU, suite.imu), (C.GNSS_RAW, suite.gnss), (C.GPS_FIX, suite.gnss),
                                   (C.GPS_VEL, suite.gnss)) if on is not None]
    meta = {"tool": "mwcv sysid-excite", "seed": int(seed), "excitation": kind, "amplitude": amplitude,
            "hold_s": hold_s, "cmd_ts_s": cmd_ts_s, "lead_in_s": lead_in_s, "duration_s": duration_s,
            "rate_hz": rate_hz, "overrides": {k: v for k, v in o.items()}}
    with BagWriter(out, custom_data={}) as w:
        w.set_custom_data("mwcv_excitation", meta)
        for t in topics:
            w.add_topic(t.name, t.type)
        k = 0
        prev_speed = plant.speed_mps
        for j, u in enumerate(U):
            t_cmd = j * steps_per_cmd * step_ns
            w.write(C.WHEEL_CMD.name, t_cmd, wheel_cmd_msg(T, t_cmd, u))
            for _ in range(steps_per_cmd):
                plant.step(u)
                k += 1
                stamp = k * step_ns
                truth = truth_from_plant(plant, k / rate_hz, prev_speed)
                prev_speed = plant.speed_mps
                for kind_, data in suite.step(k, truth):
                    for topic, msg in sensor_messages(T, stamp, kind_, data):
                        w.write(topic, stamp, msg)
                if k % n_truth == 0:
                    w.write(C.GROUND_TRUTH.name, stamp, odom_msg(T, stamp, plant.pos[0], plant.pos[1],
                                                                 plant.yaw_rad, plant.speed_mps,
                                                                 plant.yaw_rate_radps))
        counts = dict(w.counts)
    return {"out": str(out), "duration_s": len(U) * cmd_ts_s, "counts": counts, **meta}
