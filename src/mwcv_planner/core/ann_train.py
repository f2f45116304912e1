"""Training data for the ch.4 network: optimal (PMP) paths of one scenario from a grid of start
points (sec. 4.3), and the network fitted to them (``mwcv train-ann``).

Kept apart from :mod:`.ann` (the network and its closed loop, which :mod:`.planner` runs as
method ``ann``): making the data needs :func:`.planner.plan`, so here the imports point one way.
"""
from __future__ import annotations

import numpy as np
from tqdm import tqdm

from .ann import TRAIN_X0, TRAIN_Y0, Ann, train
from .errors import PlanningError
from .planner import plan
from .scenario import Problem


# ---------------------------------------------------------------------------- training data
def optimal_path(args) -> tuple[float, float, np.ndarray | None, str]:
    """PMP path from one start point (a worker of :func:`training_data`).

    ``args = (problem, x0, y0)``; returns ``(x0, y0, samples (n, 6) [V r psi x y delta] or
    None, message)``.
    """
    p, x0, y0, dt_sample = args
    try:
        r = plan(p.with_start(x0, y0), "pmp")
    except (PlanningError, ValueError) as exc:
        return x0, y0, None, str(exc)
    ts = np.arange(0.0, r.tf_s, dt_sample)
    S = np.column_stack([np.interp(ts, r.t_s, r.X[:, i]) for i in range(6)])
    return x0, y0, S, "ok"


def training_data(p: Problem, starts, jobs: int = 2, dt_sample_s: float = 0.2,
                  progress: bool = True) -> tuple[np.ndarray, list[dict]]:
    """Optimal paths from each start point, in parallel over ``jobs`` processes.

    Returns
    -------
    data : ndarray (n, 6)  samples [V r psi x y delta] of all successful paths
    report : list of dict  one per start: x0, y0, samples, status
    """
    args = [(p, float(x0), float(y0), dt_sample_s) for x0, y0 in starts]
    out, report = [], []
    # on stderr, and only when it is a terminal (disable=None): no carriage returns in CI logs
    bar = tqdm(total=len(args), desc="optimal paths", unit="start", disable=None if progress else True)
    if jobs > 1:
        import multiprocessing as mp

        with mp.get_context("fork").Pool(processes=jobs) as pool:
            results = pool.imap(optimal_path, args)
            for res in results:
                out.append(res)
                bar.set_postfix_str(f"start ({res[0]:g}, {res[1]:g})", refresh=False)
                bar.update()
    else:
        for a in args:
            out.append(optimal_path(a))
            bar.set_postfix_str(f"start ({a[1]:g}, {a[2]:g})", refresh=False)
            bar.update()
    bar.close()
    data = []
    for x0, y0, S, msg in out:
        report.append({"x0": x0, "y0": y0, "samples": 0 if S is None else int(len(S)),
                       "status": msg})
        if S is not None:
            data.append(S)
    if not data:
        raise PlanningError("not_converged", "no optimal training path could be computed")
    return np.vstack(data), report



def train_from_scenario(p: Problem, x0s=TRAIN_X0, y0s=TRAIN_Y0, seed: int = 0, jobs: int = 2,
                        progress: bool = True, max_iter: int = 1500) -> tuple[Ann, list[dict]]:
    """Training data on the start grid x0s x y0s (heading as in p) and the fitted network."""
    starts = [(x, y) for x in x0s for y in y0s]
    data, report = training_data(p, starts, jobs=jobs, progress=progress)
    meta = {"source": "mwcv train-ann", "scenario": p.name, "speed_mps": p.U,
            "goal": [float(p.Xf[3]), float(p.Xf[4]), float(p.Xf[2])],
            "train_x0_m": list(map(float, x0s)), "train_y0_m": list(map(float, y0s)),
            "paths": report}
    return train(data, seed=seed, max_iter=max_iter, meta=meta), report
