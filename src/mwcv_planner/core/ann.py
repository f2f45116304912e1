"""Real-time planning by a small neural network (thesis ch.4): a 5-20-1 network maps the
vehicle's ``[V, r, psi, x, y]`` to the front steer ``delta`` and is run in closed loop on the
model (the thesis's iterative scheme, sec. 4.3.1 steps 1-4).

Training data are optimal (PMP) paths of one scenario from a grid of start points
(sec. 4.3: "different starting points in the workspace"). Decisions where the thesis is
silent:

* tanh hidden layer, linear output, inputs and output standardised (mean/std of the data);
* input noise on V and r during training. On an optimal path V and r are fast states that
  sit at their quasi-steady values for the current steer (V ~ gV delta, r ~ gr delta), so a
  network fitted to clean data learns delta ~ r / gr: a perfect fit that is useless in
  closed loop (it holds whatever steer it has, and the vehicle circles). Each sample is
  repeated ``noise_copies`` times with Gaussian noise of the data's own standard deviation
  on V and r, which makes the network take its steer from the pose (psi, x, y). The inputs
  stay the thesis's five (sec. 4.3, I = {v, r, theta, x, y});
* the thesis trains by backpropagation in OpenNN; we compute the same gradient by
  backpropagation and minimise the mean squared error (plus a 1e-6 weight decay) with
  L-BFGS, full batch, from a seeded initialisation: deterministic, no learning rate to tune;
* closed loop: every ``dt_s`` the network's steer becomes the target of the steer state,
  ``u = (delta_ANN - delta) / dt_s`` held over the step, so the full model (eq. 3-13) and the
  common cost evaluator apply unchanged; the run stops at the closest approach to the goal.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from .errors import PlanningError
from .model import rk4_step
from .scenario import Problem

N_IN, N_HIDDEN = 5, 20
INPUT_NAMES = ("V", "r", "psi", "x", "y")
SHIPPED_WEIGHTS = "ann_weights.json"

#: Default training grid of start points [m] (heading east), and the unseen test starts.
TRAIN_X0 = (0.0, 5.0, 10.0, 15.0, 20.0)
TRAIN_Y0 = (0.0, 5.0, 10.0, 15.0, 20.0)
TEST_STARTS = ((2.5, 2.5), (7.5, 12.5), (12.5, 7.5), (17.5, 17.5))


@dataclass
class Ann:
    """The 5-20-1 network of thesis Fig. 4-1: ``delta = W2 tanh(W1 z + b1) + b2`` on
    standardised inputs z = (X[:5] - mean) / std, output scaled back by (d_mean, d_std)."""

    W1: np.ndarray  # (20, 5)
    b1: np.ndarray  # (20,)
    W2: np.ndarray  # (20,)
    b2: float
    x_mean: np.ndarray  # (5,)
    x_std: np.ndarray  # (5,)
    d_mean: float
    d_std: float
    meta: dict = field(default_factory=dict)

    def __call__(self, Z: np.ndarray) -> np.ndarray:
        """Steer [rad] for inputs ``[V, r, psi, x, y]``, shape (5,) or (n, 5)."""
        z = (np.asarray(Z, dtype=float) - self.x_mean) / self.x_std
        h = np.tanh(z @ self.W1.T + self.b1)
        return self.d_mean + self.d_std * (h @ self.W2 + self.b2)

    def to_dict(self) -> dict:
        return {"architecture": "5-20-1 tanh/linear", "inputs": list(INPUT_NAMES),
                "output": "delta [rad]", "W1": self.W1.tolist(), "b1": self.b1.tolist(),
                "W2": self.W2.tolist(), "b2": float(self.b2), "x_mean": self.x_mean.tolist(),
                "x_std": self.x_std.tolist(), "d_mean": float(self.d_mean),
                "d_std": float(self.d_std), "meta": self.meta}

    @classmethod
    def from_dict(cls, d: dict) -> "Ann":
        try:
            net = cls(W1=np.array(d["W1"], float), b1=np.array(d["b1"], float),
                      W2=np.array(d["W2"], float), b2=float(d["b2"]),
                      x_mean=np.array(d["x_mean"], float), x_std=np.array(d["x_std"], float),
                      d_mean=float(d["d_mean"]), d_std=float(d["d_std"]),
                      meta=dict(d.get("meta", {})))
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"not a valid ANN weights file: {exc}") from None
        if net.W1.shape != (N_HIDDEN, N_IN) or net.b1.shape != (N_HIDDEN,) \
                or net.W2.shape != (N_HIDDEN,) or net.x_mean.shape != (N_IN,) \
                or net.x_std.shape != (N_IN,):
            raise ValueError("ANN weights have the wrong shapes for a 5-20-1 network")
        return net

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> "Ann":
        return cls.from_dict(json.loads(Path(path).read_text()))


def shipped_weights_path() -> Path:
    return Path(str(resources.files("mwcv_planner.data").joinpath(SHIPPED_WEIGHTS)))


def load_shipped() -> Ann:
    """The network shipped in ``mwcv_planner/data/ann_weights.json`` (``mwcv train-ann``)."""
    path = shipped_weights_path()
    if not path.exists():
        raise PlanningError("bad_method", f"no shipped ANN weights at {path}; run "
                            "`mwcv train-ann` first")
    return Ann.load(path)


# ---------------------------------------------------------------------------- training
def _unpack(theta):
    i = 0
    W1 = theta[i:i + N_HIDDEN * N_IN].reshape(N_HIDDEN, N_IN)
    i += N_HIDDEN * N_IN
    b1 = theta[i:i + N_HIDDEN]
    i += N_HIDDEN
    W2 = theta[i:i + N_HIDDEN]
    i += N_HIDDEN
    return W1, b1, W2, theta[i]


def loss_and_gradient(theta: np.ndarray, Z: np.ndarray, d: np.ndarray,
                      decay: float = 1e-6) -> tuple[float, np.ndarray]:
    """Mean squared error of the standardised network and its gradient by backpropagation."""
    W1, b1, W2, b2 = _unpack(theta)
    n = Z.shape[0]
    A = Z @ W1.T + b1
    Hh = np.tanh(A)
    e = Hh @ W2 + b2 - d
    loss = float(e @ e) / n + decay * float(W1.ravel() @ W1.ravel() + W2 @ W2)
    ge = 2.0 * e / n                       # dloss/d output
    gW2 = Hh.T @ ge + 2 * decay * W2
    gb2 = ge.sum()
    gA = np.outer(ge, W2) * (1.0 - Hh**2)  # back through tanh
    gW1 = gA.T @ Z + 2 * decay * W1
    gb1 = gA.sum(axis=0)
    return loss, np.concatenate([gW1.ravel(), gb1, gW2, [gb2]])


def train(data: np.ndarray, seed: int = 0, max_iter: int = 1500, noise_copies: int = 3,
          meta: dict | None = None) -> Ann:
    """Fit the 5-20-1 network to samples ``[V r psi x y delta]`` (deterministic for a seed).

    Parameters
    ----------
    data : ndarray (n, 6)
    seed : int
        Seeds the initial weights and the input noise (``numpy.random.default_rng``).
    max_iter : int
        L-BFGS iterations.
    noise_copies : int
        Noisy copies of each sample (noise on V and r, see the module docstring); 0 = none.
    """
    data = np.asarray(data, dtype=float)
    if data.ndim != 2 or data.shape[1] != 6 or data.shape[0] < 10 \
            or not np.all(np.isfinite(data)):
        raise ValueError(f"training data must be finite with shape (n >= 10, 6), got "
                         f"{data.shape}")
    if not (0 <= noise_copies <= 50):
        raise ValueError(f"noise_copies = {noise_copies!r} is out of range [0, 50]")
    rng = np.random.default_rng(seed)
    copies = [data]
    sd = data[:, :2].std(axis=0)
    for _ in range(noise_copies):
        c = data.copy()
        c[:, :2] += rng.normal(0.0, 1.0, (len(data), 2)) * sd
        copies.append(c)
    data = np.vstack(copies)
    Xin, d = data[:, :5], data[:, 5]
    x_mean, x_std = Xin.mean(axis=0), Xin.std(axis=0)
    x_std = np.where(x_std > 1e-9, x_std, 1.0)
    d_mean, d_std = float(d.mean()), float(d.std()) or 1.0
    Z = (Xin - x_mean) / x_std
    dn = (d - d_mean) / d_std
    theta0 = np.concatenate([rng.normal(0, 1 / math.sqrt(N_IN), N_HIDDEN * N_IN),
                             np.zeros(N_HIDDEN), rng.normal(0, 1 / math.sqrt(N_HIDDEN), N_HIDDEN),
                             [0.0]])
    res = minimize(loss_and_gradient, theta0, args=(Z, dn), jac=True, method="L-BFGS-B",
                   options={"maxiter": max_iter, "maxfun": 2 * max_iter, "gtol": 1e-10,
                            "ftol": 1e-15})
    W1, b1, W2, b2 = _unpack(res.x)
    m = dict(meta or {})
    m.update({"seed": seed, "samples": int(data.shape[0]), "noise_copies": noise_copies,
              "train_mse_rad2":
              float(res.fun) * d_std**2, "iterations": int(res.nit)})
    return Ann(W1=W1.copy(), b1=b1.copy(), W2=W2.copy(), b2=float(b2), x_mean=x_mean,
               x_std=x_std, d_mean=d_mean, d_std=d_std, meta=m)


# ---------------------------------------------------------------------------- closed loop
@dataclass
class ClosedLoopRun:
    t_s: np.ndarray        # (K,)
    X: np.ndarray          # (6, K)
    u: np.ndarray          # (K,) zoh, last repeated
    dt_s: float
    inference_time_s: float  # mean wall time of one network evaluation
    solve_time_s: float    # whole closed-loop run


def closed_loop(p: Problem, net: Ann, dt_s: float = 0.05, t_max_s: float | None = None,
                near_m: float = 10.0) -> ClosedLoopRun:
    """Drive the full model with the network (thesis sec. 4.3.1, steps 1-4).

    Each step: ``delta_c = net(V, r, psi, x, y)``; ``u = (delta_c - delta) / dt_s`` held for
    ``dt_s`` (RK4). Stops at the closest approach to the goal position once within
    ``near_m`` of it.

    Raises
    ------
    PlanningError
        ``goal_not_reached`` if the vehicle never comes within ``near_m`` of the goal before
        ``t_max_s`` (default: 3 times the straight-line time plus 30 s).
    """
    if not (1e-3 <= dt_s <= 1.0):
        raise ValueError(f"dt_s = {dt_s!r} is out of range [0.001, 1] s")
    gx, gy = p.goal_xy
    dist0 = math.hypot(gx - p.X0[3], gy - p.X0[4])
    t_max_s = t_max_s or 3.0 * dist0 / p.U + 30.0
    X = p.X0.astype(float).copy()
    ts, Xs, us = [0.0], [X.copy()], []
    t_inf = 0.0
    t0 = time.perf_counter()
    d_prev = math.hypot(gx - X[3], gy - X[4])
    n_sub = max(1, int(math.ceil(dt_s / 0.01)))
    k = 0
    while ts[-1] < t_max_s:
        ti = time.perf_counter()
        delta_c = float(net(X[:5]))
        t_inf += time.perf_counter() - ti
        u = (delta_c - X[5]) / dt_s
        Xn = rk4_step(p, X, u, dt_s, substeps=n_sub)
        d = math.hypot(gx - Xn[3], gy - Xn[4])
        if d_prev < near_m and d > d_prev:
            break  # X is the closest approach
        X, d_prev = Xn, d
        us.append(u)
        ts.append(ts[-1] + dt_s)
        Xs.append(X.copy())
        k += 1
        if not np.all(np.isfinite(X)):
            raise PlanningError("goal_not_reached", f"ANN closed loop diverged at t = {ts[-1]:.2f} s")
    else:
        raise PlanningError("goal_not_reached", f"ANN closed loop did not come within {near_m:g} m "
                            f"of the goal in {t_max_s:.0f} s (closest: {d_prev:.1f} m)")
    if k == 0:
        raise PlanningError("goal_not_reached", "ANN closed loop stopped at the start")
    us.append(us[-1])
    return ClosedLoopRun(t_s=np.array(ts), X=np.array(Xs).T, u=np.array(us), dt_s=dt_s,
                         inference_time_s=t_inf / (k + 1),
                         solve_time_s=time.perf_counter() - t0)
