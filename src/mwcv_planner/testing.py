"""Planning scenarios nobody tuned the planner to, for the tests and the benchmarks (pure: no
rclpy; kept out of the planner core, which never needs them)."""
from __future__ import annotations

import math

import numpy as np


def generated_scenario(seed: int) -> dict:
    """A seeded scenario dict of the shipped format: start (0, 0, 0), a goal 45-75 m away in a
    random direction and heading, 1-3 obstacles (sigma 1.5-3 m) on or next to the straight line,
    speed 2.5-8 m/s, the shipped weights, free final time, no borders."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 4))
    U = float(rng.uniform(2.5, 8.0))
    L, ang = rng.uniform(45, 75), rng.uniform(-0.6, 0.9)
    gx, gy = L * math.cos(ang), L * math.sin(ang)
    gpsi = math.degrees(2 * ang) if rng.random() < 0.5 else float(rng.uniform(-90, 90))
    obs = []
    for f in np.sort(rng.uniform(0.25, 0.8, n)):
        sig = float(rng.uniform(1.5, 3.0))
        off = float(rng.uniform(-1.0, 1.0)) * sig
        obs.append(dict(x=float(f * gx - off * math.sin(ang)), y=float(f * gy + off * math.cos(ang)),
                        sigma=sig, c=1.0))
    return dict(name=f"generated{seed}", speed=U, start=dict(x=0, y=0, psi_deg=0),
                goal=dict(x=float(gx), y=float(gy), psi_deg=float(gpsi)), tf="free",
                weights=dict(Q_diag=[1, 1, 0, 0, 1e-2, 10], R=10), obstacles=obs, repulsor_weight=30,
                attractor=dict(weight=1, sigma=30))
