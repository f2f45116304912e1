"""Benchmarks of the heading-control package for ``mwcv bench`` (control section).

``control.mpc_qp``: the time of the mpc controller's QP per control step (OSQP update + solve,
warm-started), in closed loop on the plant core at 100 Hz through the limited 25 deg step and
the 35 deg sinusoid: p50 / p99 / max of the wall time (what the node's time budget is checked
against), the same of the thread's CPU time (insensitive to other processes taking the core,
which matters on a shared machine), OSQP's own run time, the fraction of the 10 ms period,
iterations, and how many steps the node's default budget would have sent to the fallback.
"""
from __future__ import annotations

import math
import time

import numpy as np


def _bench_mpc_qp(ctx) -> dict:
    from mwcv_msgs_py.plant_model import HeadingPlant

    from .core import designs, scenarios
    dt = 0.01
    budget = designs.DEFAULTS["mpc_time_budget_s"]
    wall, cpu, osqp_t, iters = [], [], [], []
    for name in ("step25", "sine35"):
        sc = scenarios.get(name)
        c = designs.build("mpc", mpc_time_budget_s=math.inf).make(dt, 3.0)
        solve = c._solver.solve

        def timed(**kw):
            t0 = time.thread_time()
            res = solve(**kw)
            cpu.append(time.thread_time() - t0)
            osqp_t.append(res.info.run_time)
            iters.append(res.info.iter)
            return res
        c._solver.solve = timed
        plant = HeadingPlant(dt_s=dt, actuator_limit=3.0)
        n = int(round((4.0 if ctx.quick else sc.duration_s) / dt))
        r = sc.reference_deg(np.arange(n) * dt)
        for k in range(n):
            plant.step(c.step(float(r[k]), plant.heading_deg))
            wall.append(c.last_solve_s)
    wall, cpu, osqp_t = (np.array(a) * 1e3 for a in (wall, cpu, osqp_t))
    out = {"steps": int(wall.size), "horizon_steps": designs.DEFAULTS["mpc_horizon_steps"]}
    for key, a in (("wall", wall), ("cpu", cpu), ("osqp", osqp_t)):
        out[f"qp_{key}_p50_ms"] = float(np.percentile(a, 50))
        out[f"qp_{key}_p99_ms"] = float(np.percentile(a, 99))
        out[f"qp_{key}_max_ms"] = float(a.max())
    out["qp_wall_p99_share_of_period"] = out["qp_wall_p99_ms"] / (dt * 1e3)
    out["ratio_qp_wall_p50_ms"] = ctx.ratio(out["qp_wall_p50_ms"] * 1e-3)
    out["iterations_p50"] = float(np.percentile(iters, 50))
    out["iterations_p99"] = float(np.percentile(iters, 99))
    out["late_at_default_budget"] = int(np.sum(wall > budget * 1e3))
    return out


BENCHES = {"control.mpc_qp": _bench_mpc_qp}
