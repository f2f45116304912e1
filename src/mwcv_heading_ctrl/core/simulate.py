"""In-process closed loop: a controller core on the ch.7 plant core, one scenario (no ROS).

Sampled at the controller's rate: at sample k the controller reads ``q(y_k + n_k)`` (y = psi + d,
n the scenario's noise, q an optional quantiser), its command is applied ``delay_steps`` samples
later and held for one sample (exact ZOH plant, clipped at the plant's own actuator limit).

``delay_steps = 0`` is the thesis's "simulation" (Simulink, no transport delay); the node graph
over DDS behaves like ``delay_steps = 1`` (the node's stability check assumes so), which is the
analogue of the thesis's processor-in-the-loop runs. ``quantum_deg`` / ``quantum_cmd`` mimic the
PIL serial link, which sent the heading error and the command as integers.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mwcv_msgs_py.plant_model import HeadingPlant, PlantModel

from .scenarios import Scenario


@dataclass
class Run:
    t: np.ndarray  # sample times [s]
    r: np.ndarray  # reference [deg]
    y: np.ndarray  # output psi + d [deg]
    meas: np.ndarray  # what the controller read [deg]
    u: np.ndarray  # commands as computed (N x 4)
    saturated: np.ndarray  # controller reported saturation


def quantize(x, q: float):
    return x if not q else np.round(np.asarray(x) / q) * q


def simulate(controller, sc: Scenario, dt_s: float, plant_limit: float = np.inf, delay_steps: int = 0,
             quantum_deg: float = 0.0, quantum_cmd: float = 0.0, model: PlantModel | None = None) -> Run:
    """Run ``sc`` with ``controller`` (a fresh core from :func:`designs.build(...).make`)."""
    if delay_steps < 0:
        raise ValueError(f"delay_steps must be >= 0, got {delay_steps}")
    plant = HeadingPlant(model, dt_s=dt_s, actuator_limit=plant_limit if np.isfinite(plant_limit) else np.inf)
    n = int(round(sc.duration_s / dt_s)) + 1
    t = np.arange(n) * dt_s
    r = sc.reference_deg(t)
    d = sc.disturbance(t)
    noise = sc.noise(n, dt_s)
    y = np.empty(n)
    meas = np.empty(n)
    u = np.empty((n, 4))
    sat = np.zeros(n, bool)
    queue = [np.zeros(4)] * delay_steps
    for k in range(n):
        y[k] = plant.heading_deg + d[k]
        meas[k] = quantize(y[k] + noise[k], quantum_deg)
        u[k] = controller.step(r[k], meas[k])
        if quantum_cmd:  # rounding must not carry a command past the controller's limit
            u[k] = np.clip(quantize(u[k], quantum_cmd), -controller.limit, controller.limit)
        sat[k] = controller.saturated
        queue.append(u[k])
        plant.step(queue.pop(0))
    return Run(t, r, y, meas, u, sat)
