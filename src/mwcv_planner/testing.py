"""Planning scenarios nobody tuned the planner to, for the tests and the benchmarks (pure: no
rclpy; kept out of the planner core, which never needs them)."""
from __future__ import annotations

import functools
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


#: the weights of the fixed-tf generated scenarios (the shipped 9 km/h ones')
FIXED_TF_WEIGHTS = {"Q_diag": [1.0, 1.0, 0.0, 0.0, 1.0e-2, 10.0], "R": 10.0}


def fixed_tf_scenario(seed: int, tf_range=(11.0, 16.0)) -> dict:
    """A fixed-final-time scenario of the shipped format nobody tuned the DP to (issue 23):
    start at the origin with a random heading, the goal at a random bearing and distance the
    horizon can cover with 85-95 % of its path length, a goal heading within 40 deg of the
    bearing, 1-3 obstacles (sigma 1.5-2.5 m) near the straight line but at least 4 sigma from
    both ends, speed 2.5-7.8 m/s."""
    rng = np.random.default_rng(seed)
    U = float(rng.uniform(2.5, 7.8))
    tf = float(rng.uniform(*tf_range))
    d = U * tf * float(rng.uniform(0.85, 0.95))
    psi0 = float(rng.uniform(-30, 30))
    bearing = psi0 + float(rng.uniform(-50, 50))
    gx, gy = d * math.cos(math.radians(bearing)), d * math.sin(math.radians(bearing))
    psif = bearing + float(rng.uniform(-40, 40))
    obs = []
    for _ in range(int(rng.integers(1, 4))):
        for _try in range(50):
            s = float(rng.uniform(1.5, 2.5))
            t = float(rng.uniform(0.2, 0.8))
            off = float(rng.uniform(-6, 6))
            nx, ny = -gy / d, gx / d
            ox, oy = t * gx + off * nx, t * gy + off * ny
            if min(math.hypot(ox, oy), math.hypot(ox - gx, oy - gy)) >= 4 * s and all(
                    math.hypot(ox - o["x"], oy - o["y"]) > 2 * (s + o["sigma"]) for o in obs):
                obs.append({"x": ox, "y": oy, "sigma": s, "c": 1.0})
                break
    return {"name": f"generated_{seed}", "speed": U,
            "start": {"x": 0.0, "y": 0.0, "psi_deg": psi0},
            "goal": {"x": gx, "y": gy, "psi_deg": psif}, "tf": tf, "weights": FIXED_TF_WEIGHTS,
            "obstacles": obs, "repulsor_weight": 30.0,
            "attractor": {"weight": 1.0, "sigma": 30.0}}


@functools.cache
def shipped_plan(name: str, method: str):
    """``plan(load_scenario(name), method)`` with the defaults, computed once per test process
    and shared by the tests that ask for the same one (issue 18: suite time; e.g. the direct
    plan of one_obstacle_28kmh is both test_planner_methods' PMP comparison and
    test_planner_speed's global-stage case). Callers only read the result."""
    from mwcv_planner.core.planner import plan
    from mwcv_planner.core.scenario import load_scenario
    return plan(load_scenario(name), method)


@functools.cache
def shipped_multistart(name: str, N: int = 120, max_obstacles: int = 4):
    """``direct.solve_multistart`` (the blind many-start reference) of shipped scenario
    ``name``, once per test process, shared like :func:`shipped_plan`. Read only."""
    from mwcv_planner.core.direct import solve_multistart
    from mwcv_planner.core.scenario import load_scenario
    return solve_multistart(load_scenario(name), N=N, max_obstacles=max_obstacles)
