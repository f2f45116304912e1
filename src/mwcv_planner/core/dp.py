"""Dynamic Programming on a discretised grid (thesis ch.5, eq. 5-1..5-14): the global reference.

Grid and model (decisions where the thesis is silent)
------------------------------------------------------
* State grid: the thesis's DP constraints (eq. 5-14) list psi, x, y and delta, so the grid is
  over ``(x, y, psi, delta)``. Its bounds in eq. 5-14 (psi in [0, pi], x, y in [0, 100],
  delta in [0, 1] rad) fit only a left turn inside a 100 m square, and grid sizes are not
  given at all. Fixed bounds fitted to a few scenarios fail on others (issue 23), so the
  grid is **sized from the scenario** (:func:`_coarse_level`):

  - x, y: the box around the start, the goal and the obstacles that matter, plus a margin
    that grows with the path length the horizon forces beyond the straight line (fixed tf:
    the path length ``L = U tf`` bounds every reachable point to the ellipse
    ``|P - start| + |P - goal| <= L``; the box is clipped to it and cells outside it are not
    computed);
  - psi: the start and goal headings and the start-goal bearing, plus a margin and, for a
    fixed tf, ``acos(d / L)`` (the heading a path of length L must be able to deviate from
    the bearing to use its length up);
  - delta: ``+-delta_max``, a symmetric range (obstacles can be passed on either side).

* Refinement (:func:`solve_dp`): the first level is that whole box at the coarse spacings;
  every further level halves the x, y and psi spacings on a **tube** around the previous
  level's path: the (x, y, psi) cells within ``tube_cells`` previous-level cells of it
  (Chebyshev distance, KD-tree), the delta band of the path, and, per stage, only the cells
  whose nearest previous-level point is within ``tube_cells`` previous stages in time. The
  stage time and the steer spacing stay those of the first level by default
  (``refine_delta_dt=False``): halving them too doubles the stages and the steer nodes and
  the semi-Lagrangian interpolation error per unit time (~h^2 / dt) then shrinks only
  linearly; measured on a 7.8 m/s S-route it was both slower and worse (J 1.11 vs 0.92 of
  the direct solution's). The route (which side of each obstacle) is chosen by the global
  coarse pass; the tube levels make it precise. A free final time is solved by value
  iteration on the first level only; the tube levels fix the horizon at that level's final
  time (J is stationary in tf at the optimum, so this costs second order).
* Routes (issue 23, generated scenario 4): the obstacle field has a local optimum per side
  of each obstacle, and a coarse grid's cost estimate can rank them wrongly (the 4 m box's
  J_grid was 273 for paths whose real cost is 24-62: trilinear interpolation of a convex
  value function overestimates it at every stage), so the DP must not commit to the side
  its best path takes. :func:`_other_classes` keeps the DP's best path of **other
  obstacle-side classes**: for each obstacle the best path passes, the coarse recursion is
  run again with a barrier, the half-line from the obstacle's centre through the best
  path's closest point, that no step may cross (its transitions cost ``_BIG``; the same
  transitions otherwise, cached, so a pass costs one backward recursion, 0.1-0.5 s); that
  gives the best grid path passing that obstacle on the other side, the others free. The
  distinct classes (each obstacle's side, by the parity of crossings of the opposite
  half-line) are ranked by J_grid and the best ``classes - 1`` of them join the refinement
  below as seeds; the costs are compared only after the refinement (the grid's are not
  comparable). This is still DP: the global search over routes is the grid's, the NLP is
  the documented local polish of each DP solution. Not taken (not tried): a k-best
  traceback of one value function (near-optimal paths of one value function are mostly
  the best path shifted by a cell, in its class; the class is what has to differ) and a
  homotopy-augmented state (2^n_obstacles copies of the grid). The
  refinement of a path that hugs an obstacle (the coarse paths pass at ~1 sigma) can slip
  through the obstacle into the neighbouring class (measured on generated scenario 4: both
  other-class seeds refined to the DP's own class at 44.6 instead of J* = 23.8), hence the
  **continuation** (``nlp_inflate``): each seed is refined first with every obstacle's sigma
  x1.5, then with the real sigma from there (both seeds then reached J*, 5-9 + 3 IPOPT
  iterations; the DP's own class refined to 54.8 instead of 61.9 that way).
* A path that reaches the edge of its grid (x, y box, psi or delta range, the tube, or the
  control range on more than one stage) is a grid problem, not infeasibility: that level is
  recomputed on a grown grid (margin, psi margin, delta range, tube width or n_u x1.5, up
  to ``max_grow`` times) and the growths are reported. Only a problem that no grown grid
  solves raises ``infeasible``.
* Reduced model: V and r of eq. 3-11 settle in ~0.1 s (eigenvalues -19 and -12 1/s at
  2.5 m/s for the default vehicle), much faster than a path of tens of seconds, so on the
  grid they are on their slow manifold for the current steer and steer rate
  (``V = gV delta + cV u, r = gr delta + cr u``, :meth:`Coefficients.steady_state_gains`,
  :func:`_lag_gains`; the u term is the lag of a ramping steer, a third of the yaw rate
  at 7.8 m/s and 0.5 rad/s, without which the grid's paths turn early); psi, x, y follow
  eq. 3-11/3-12 with a midpoint step (eq. 5-6 is the explicit Euler form; midpoint is
  second order at no cost). The path itself is then produced on the **full** model: a forward
  pass chooses u at every stage from the value function and integrates eq. 3-13.
* Controls: ``u = j * d_delta / dt`` for ``j in -n_u..n_u``, so that the next steer lands on a
  grid node (no interpolation along delta) — the control set is the steer grid's. A step
  depends on the two steers only through their mean, so the transitions are computed once
  per mean steer (``2 n_delta - 1`` of them), not per (steer, control) pair.
* Stage cost ``g_D = dt * L`` (eq. 5-8): the V, r, delta terms at the step's midpoint, the
  position terms (repulsors, attractor, x^2, y^2) by Simpson's rule with samples at most
  1 m and sigma / 2 apart (a stage can be 8 m long; a midpoint rule steps over obstacles).
* Free final time: value iteration of eq. 5-13 to a stationary value function, with the
  option of stopping at every stage at the terminal cost ``h`` (eq. 5-3/5-10); ``h`` is a
  quadratic penalty on the distance to the goal pose (a soft form of the final conditions of
  eq. 3-23 that a grid can represent). Fixed final time: ``N = tf / dt`` backward stages of
  eq. 5-13 with ``J_NN = h`` (values stored as float32 for the forward pass).
* Values between nodes: trilinear interpolation in (x, y, psi). The transitions are the
  same at every stage, so each (steer node, control) pair's interpolation is precomputed
  once per level as a sparse matrix (8 weights per row, float32) and one Bellman stage is
  a compiled CSR product per pair plus a minimum (:func:`_matvec`); values are float32.
  Profiled (cProfile, 7.8 m/s S-route, default grid): the per-cell numpy gathers and the
  stage-cost construction took 41 of 53 s; with the sparse rows, the gains and heading
  trigonometry computed once per level and each repulsor's Simpson samples only on the
  cells within 6 sigma plus a stage of it, the same solve took 23 s (same path, same J).
* Final conditions and the last stages (issue 23): the grid path ends within about a cell
  of the goal (the soft terminal cost), 0.3-1.4 m measured, and its cost carries the grid's
  interpolation error (J of the DP path 1.0-1.3 J* on the issue's and generated scenarios at
  the default grid). PMP and the direct method meet eq. 3-23 exactly. The DP path is
  therefore **refined** (:func:`_refine_nlp`, ``refine_nlp``): the collocation NLP of the
  direct method (final pose as constraints, the repulsor fields in the cost, a free tf
  free) started from the DP path, which converges in 3-12 IPOPT iterations (0.5-3 s) to the
  local optimum of the route the DP chose; it is started from the finest level's path and
  from every coarser level's (a tube level can drift into a costlier route:
  two_obstacles_9kmh's tube path refines to 1.027 J*, its coarse path to J*) and the cheapest
  refined path that ends within 0.1 m and keeps every sigma wins. The DP keeps its role of
  the thesis: the global search over routes, which a local method cannot do (on a generated
  scenario the direct method's guesses gave J* = 42.1 and the refined DP path 29.2). The
  DP path's own J and end error are reported (``grid.refine``). Chosen over the other
  ways to reach the goal (a boundary-value correction of the last stages, an iterated
  tube, a 1-D search over tf): each of those leaves the grid's cost error in J (the
  iterated tube only halves it per level at 2-3x the time), the refinement removes it for
  the cost of one warm NLP solve. The winner is solved once more on intervals of at most
  ``nlp_max_interval_s`` = 0.15 s (``nlp_intervals`` doubled: 240 beyond an 18 s horizon)
  from its 120-interval solution: the zoh control's discretisation costs O(h^2), measured
  on fresh seed 402 (32.7 s): J = 224.75, 219.77, 218.38 on 120, 240, 480 intervals, PMP
  217.94; 2-3 IPOPT iterations. If it fails (IPOPT, or a sigma), the DP path is
  **polished** (:func:`_polish`): a minimum-norm correction of the controls, spread over the path by
  ``n_polish`` hat functions, found by Gauss-Newton on the full model, that zeroes the final
  x, y, psi and delta errors. It is **obstacle-aware**: if the plain step's path comes
  within an obstacle's or border's sigma, the correction is recomputed with the
  linearised clearances (sigma + 10 %) as QP constraints at every iteration (with a
  backtracking line search), and if no correction keeps every clearance the DP's own path
  is returned (``polish.dropped`` says so; the end error is then the grid's). Its size (and
  the end error before it) is reported, so the DP's own result stays visible;
  ``DPGrid(polish=False)`` turns it off. An earlier variant minimised the full cost J by
  SLSQP over the hat coefficients (rollouts inside the optimiser): 327 rollouts and 28 s
  CPU on a 36 s horizon, and it did not converge; dropped.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, replace

import numpy as np
from scipy.spatial import cKDTree

from .errors import PlanningError
from .model import NP, potential, rk4_step, running_cost
from .scenario import Problem

_BIG = 1.0e12  # value of forbidden (off-grid) states
# a start value above this is a mixture of forbidden states (interpolated with weight
# >= 1e-4): no admissible stage sequence; real costs are < 1e7 (J ~ 1e2..1e3, terminal
# penalty W_terminal * (100 m)^2 = 1e5 for the defaults)
_INFEASIBLE = 1.0e-4 * _BIG
_NU_MAX = 6  # largest control set j = -6..6 steer steps per stage that the growth reaches
_ELL = 10.0  # [m/rad] weight of heading and steer errors relative to position (terminal cost)


@dataclass(frozen=True)
class DPGrid:
    """Resolution and extent of the DP grid (thesis gap: not given).

    Attributes
    ----------
    dxy_m, dpsi_deg, ddelta_rad : spacings of x and y [m], psi [deg], delta [rad] of the
        first (coarse, whole-box) level; every further level halves them
    delta_max_rad : initial steer range [-delta_max, delta_max] [rad] (grown when the path
        saturates it)
    n_u : controls j = -n_u..n_u steer-grid steps per stage
    margin_m : least margin of the x, y box around start, goal and obstacles [m]
    psi_margin_deg : margin of the psi range around the start/goal headings and bearing [deg]
    step_cells : distance travelled per stage, in x-y cells (sets dt = step_cells dxy / U)
    W_terminal : weight of the terminal penalty h per m^2 of position error; heading and
        steer errors count as 10 m per rad
    max_sweeps : cap on value-iteration sweeps (free final time)
    levels : number of grids: the coarse box, then levels - 1 tube refinements
    refine_delta_dt : also halve the steer spacing and the stage time per level
    tube_cells : half-width of a refinement tube, in cells of the previous level
    max_grow : how many times one level may grow its grid when its path reaches an edge
    polish : correct the final controls to meet the goal pose exactly (see module doc)
    n_polish : hat functions of that correction
    refine_nlp : the end-constrained local refinement of the DP path (see module doc)
    nlp_intervals : collocation intervals of that refinement
    classes : obstacle-side classes refined: the DP's best path's and up to ``classes - 1``
        others, each the DP's best path with one obstacle passed on the other side (see
        the module doc, "Routes"); 1 = the best path's only
    nlp_inflate : the obstacles' sigma factor of the continuation step of the refinement
        (1 = none; see the module doc, "Routes")
    nlp_class_max_iter : IPOPT's iteration limit for the other classes' seeds (each of their
        two solves; measured: they converge in 5-13, one that did not took 47 s wall at
        load 16 to a path at 33x J*, fresh seed 408)
    nlp_max_interval_s : the winner's final refinement uses intervals of at most this [s]
        (``nlp_intervals`` doubled as needed, see the module doc, "Final conditions")
    """

    dxy_m: float = 4.0
    dpsi_deg: float = 10.0
    ddelta_rad: float = 0.07
    delta_max_rad: float = 0.28
    n_u: int = 2
    margin_m: float = 12.0
    psi_margin_deg: float = 30.0
    step_cells: float = 2.0
    W_terminal: float = 10.0
    max_sweeps: int = 400
    levels: int = 2
    tube_cells: float = 3.0
    max_grow: int = 4
    polish: bool = True
    n_polish: int = 8
    refine_delta_dt: bool = False
    refine_nlp: bool = True
    nlp_intervals: int = 120
    classes: int = 3
    nlp_inflate: float = 1.5
    nlp_max_interval_s: float = 0.15
    nlp_class_max_iter: int = 60

    def __post_init__(self):
        for name, lo, hi in (("dxy_m", 0.05, 50.0), ("dpsi_deg", 0.1, 90.0),
                             ("ddelta_rad", 1e-3, 0.5), ("delta_max_rad", 1e-3, 1.0),
                             ("margin_m", 0.0, 500.0), ("psi_margin_deg", 0.0, 180.0),
                             ("step_cells", 0.25, 10.0), ("W_terminal", 1e-6, 1e9),
                             ("tube_cells", 1.0, 50.0), ("nlp_inflate", 1.0, 4.0),
                             ("nlp_max_interval_s", 1e-3, 10.0)):
            v = getattr(self, name)
            if not (math.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"DPGrid.{name} = {v!r} is out of range [{lo:g}, {hi:g}]")
        for name, lo, hi in (("n_u", 1, 10), ("max_sweeps", 10, 100000), ("levels", 1, 5),
                             ("max_grow", 0, 10), ("n_polish", 2, 50),
                             ("nlp_intervals", 20, 2000), ("classes", 1, 8),
                             ("nlp_class_max_iter", 5, 3000)):
            v = getattr(self, name)
            if not (isinstance(v, int) and lo <= v <= hi):
                raise ValueError(f"DPGrid.{name} = {v!r} is out of range [{lo}, {hi}]")

    @classmethod
    def coarse(cls) -> "DPGrid":
        """A fast grid for tests and quick looks: one level at 4 m, 10 deg, 0.07 rad."""
        return cls(dxy_m=4.0, dpsi_deg=10.0, ddelta_rad=0.07, delta_max_rad=0.28, n_u=1,
                   levels=1)

    def describe(self) -> str:
        """One-line statement of the grid (for tables next to the DP figures)."""
        fine = 2 ** (self.levels - 1)
        fd = fine if self.refine_delta_dt else 1
        return (f"{self.dxy_m:g} m / {self.dpsi_deg:g} deg / {self.ddelta_rad:g} rad box"
                + (f" + {self.levels - 1} tube level(s) to {self.dxy_m / fine:g} m / "
                   f"{self.dpsi_deg / fine:g} deg / {self.ddelta_rad / fd:g} rad"
                   if self.levels > 1 else "")
                + (f", {self.classes} obstacle-side classes" if self.refine_nlp
                   and self.classes > 1 else "")
                + (f", refined by a {self.nlp_intervals}-interval NLP (intervals <= "
                   f"{self.nlp_max_interval_s:g} s for the winner)" if self.refine_nlp else ""))


@dataclass
class DPSolution:
    t_s: np.ndarray           # (K,)
    X: np.ndarray             # (6, K) full-model path of the forward pass
    u: np.ndarray             # (K,) zoh, last sample repeated
    J_grid: float             # value function at the start (the DP's own cost estimate)
    sweeps: int
    solve_time_s: float       # all levels + polish
    grid: dict                # finest level: sizes, bounds, dt; plus every level's figures


def _axis(lo, hi, h, anchor):
    """Regular axis of spacing h covering [lo, hi] with a node exactly at ``anchor``
    (at least two nodes)."""
    i0 = math.floor((lo - anchor) / h + 1e-9)
    i1 = math.ceil((hi - anchor) / h - 1e-9)
    return anchor + h * np.arange(i0, max(i1, i0 + 1) + 1)


class _Level:
    """One grid: regular x, y, psi, delta axes and the active (x, y, psi) cells.

    Values are stored compactly, ``V[delta index, active cell]``, with one extra column
    (index ``n``) holding ``_BIG`` for every inactive or off-grid cell.
    """

    def __init__(self, x, y, psi, delta, active=None, t_cell=None):
        self.x, self.y, self.psi, self.delta = x, y, psi, delta
        self.shape = (delta.size, x.size, y.size, psi.size)
        nxyp = x.size * y.size * psi.size
        flat = np.arange(nxyp) if active is None else np.flatnonzero(active.ravel())
        # tube levels: cells ordered by the time of their nearest previous-level point, so
        # that the cells of one stage's time window are one contiguous slice
        self.t_cell = None
        if t_cell is not None:
            key = t_cell.ravel()[flat]
            order = np.argsort(key, kind="stable")
            flat, self.t_cell = flat[order], key[order]
        self.n = int(flat.size)
        self.index = np.full(nxyp, self.n, dtype=np.int32)
        self.index[flat] = np.arange(self.n, dtype=np.int32)
        ix, iy, ip = np.unravel_index(flat, (x.size, y.size, psi.size))
        self.X, self.Y, self.P = x[ix], y[iy], psi[ip]
        self.ip = ip.astype(np.int32)  # heading node of each cell (:func:`_stage_cost_level`)

    @property
    def n_states(self) -> int:
        return int(self.n * self.delta.size)

    def corners(self, xq, yq, pq):
        """Compact indices (8, n) of the trilinear corners of the queries and the weights."""
        x, y, psi = self.x, self.y, self.psi
        valid = ((xq >= x[0]) & (xq <= x[-1]) & (yq >= y[0]) & (yq <= y[-1])
                 & (pq >= psi[0]) & (pq <= psi[-1]))
        fx = (xq - x[0]) / (x[1] - x[0])
        fy = (yq - y[0]) / (y[1] - y[0])
        fp = (pq - psi[0]) / (psi[1] - psi[0])
        ix = np.clip(np.floor(fx).astype(np.int64), 0, x.size - 2)
        iy = np.clip(np.floor(fy).astype(np.int64), 0, y.size - 2)
        ip = np.clip(np.floor(fp).astype(np.int64), 0, psi.size - 2)
        w = np.stack([np.clip(fx - ix, 0, 1), np.clip(fy - iy, 0, 1),
                      np.clip(fp - ip, 0, 1)]).astype(np.float32)
        ny, npsi = y.size, psi.size
        base = (ix * ny + iy) * npsi + ip
        off = np.array([0, 1, npsi, npsi + 1, ny * npsi, ny * npsi + 1, ny * npsi + npsi,
                        ny * npsi + npsi + 1])
        idx = self.index[np.where(valid, base, 0)[None, :] + off[:, None]]
        idx[:, ~valid] = self.n
        return idx, w

    @staticmethod
    def lerp(Vrow, c):
        """Trilinear interpolation of one delta row ``Vrow`` (n + 1,) at corners ``c``."""
        idx, (wx, wy, wp) = c
        v = Vrow[idx]
        a = v[0::2] * (1 - wp) + v[1::2] * wp      # along psi: (4, n)
        b = a[0::2] * (1 - wy) + a[1::2] * wy      # along y:   (2, n)
        return b[0] * (1 - wx) + b[1] * wx

    def corners8(self, xq, yq, pq):
        """The trilinear interpolation as a sparse row per query: compact column indices
        (n, 8) int32 and the products of the weights (n, 8) float32 (a CSR matrix with 8
        entries per row, see :func:`_matvec`)."""
        idx, (wx, wy, wp) = self.corners(xq, yq, pq)
        w = np.empty((8, idx.shape[1]), dtype=np.float32)
        for k in range(8):  # corner k = (bit 2: x + 1, bit 1: y + 1, bit 0: psi + 1)
            w[k] = ((wx if k & 4 else 1 - wx) * (wy if k & 2 else 1 - wy)
                    * (wp if k & 1 else 1 - wp))
        return np.ascontiguousarray(idx.T.astype(np.int32)), np.ascontiguousarray(w.T)

    def info(self) -> dict:
        return {"shape_delta_x_y_psi": list(self.shape), "active_cells_x_y_psi": self.n,
                "n_states": self.n_states,
                "x_range_m": [float(self.x[0]), float(self.x[-1])],
                "y_range_m": [float(self.y[0]), float(self.y[-1])],
                "psi_range_deg": [math.degrees(self.psi[0]), math.degrees(self.psi[-1])],
                "delta_range_rad": [float(self.delta[0]), float(self.delta[-1])],
                "spacing_xy_m": float(self.x[1] - self.x[0]),
                "spacing_psi_deg": math.degrees(self.psi[1] - self.psi[0]),
                "spacing_delta_rad": float(self.delta[1] - self.delta[0])}


try:  # scipy's compiled CSR product, on row slices without copying (8 entries per row)
    from scipy.sparse import _sparsetools

    def _matvec(idx, w, V, a, b):
        """Rows a:b of the interpolation matrix (idx, w of :meth:`_Level.corners8`) times V."""
        out = np.zeros(b - a, dtype=np.float32)
        _sparsetools.csr_matvec(b - a, V.size, 8 * np.arange(b - a + 1, dtype=np.int32),
                                idx[a:b].ravel(), w[a:b].ravel(), V, out)
        return out
except ImportError:  # pragma: no cover - private module moved: the numpy gather (3x slower)
    def _matvec(idx, w, V, a, b):
        return np.einsum("nk,nk->n", V[idx[a:b]], w[a:b])


def _bearing_branch(p: Problem) -> float:
    """Start-goal bearing on the branch nearest the mean of the two headings."""
    b = math.atan2(p.Xf[4] - p.X0[4], p.Xf[3] - p.X0[3])
    mid = 0.5 * (p.X0[2] + p.Xf[2])
    return b + 2 * math.pi * round((mid - b) / (2 * math.pi))


def _coarse_level(p: Problem, g: DPGrid, margin_m: float, psi_margin: float,
                  delta_max: float) -> _Level:
    """The whole-box first level, sized from the scenario (see the module docstring)."""
    S, G = p.X0[3:5], p.Xf[3:5]
    d = float(np.hypot(*(G - S)))
    L = p.U * p.tf if p.tf is not None else None
    pts = [S, G]
    for rx, ry, s, _c in p.obstacles:
        # an obstacle matters if a path of the horizon's length can come within 3 sigma of it
        P = np.array([rx, ry])
        if L is None or np.hypot(*(P - S)) + np.hypot(*(P - G)) <= L + 6 * s:
            pts.append(P)
    pts = np.array(pts)
    m = margin_m
    psi_extra = 0.0
    if L is not None:
        b = 0.5 * math.sqrt(max(L * L - d * d, 0.0))   # semi-minor axis of the ellipse
        m = max(m, 0.5 * b)
        psi_extra = math.acos(min(1.0, d / L)) if L > 0 else 0.0
    lo, hi = pts.min(axis=0) - m, pts.max(axis=0) + m
    if L is not None:
        # clip to the ellipse's bounding box (plus a cell)
        c, a = 0.5 * (S + G), 0.5 * L
        b = 0.5 * math.sqrt(max(L * L - d * d, 0.0))
        th = math.atan2(G[1] - S[1], G[0] - S[0])
        ex = math.sqrt((a * math.cos(th)) ** 2 + (b * math.sin(th)) ** 2) + g.dxy_m
        ey = math.sqrt((a * math.sin(th)) ** 2 + (b * math.cos(th)) ** 2) + g.dxy_m
        lo = np.maximum(lo, c - [ex, ey])
        hi = np.minimum(hi, c + [ex, ey])
    x = _axis(lo[0], hi[0], g.dxy_m, p.Xf[3])
    y = _axis(lo[1], hi[1], g.dxy_m, p.Xf[4])
    heads = [p.X0[2], p.Xf[2], _bearing_branch(p)]
    ps = psi_margin + psi_extra
    psi = _axis(min(heads) - ps, max(heads) + ps, math.radians(g.dpsi_deg), p.Xf[2])
    nd = max(1, int(math.ceil(delta_max / g.ddelta_rad - 1e-9)))
    delta = g.ddelta_rad * np.arange(-nd, nd + 1)
    active = None
    if L is not None:
        Xg, Yg = np.meshgrid(x, y, indexing="ij")
        inside = (np.hypot(Xg - S[0], Yg - S[1]) + np.hypot(Xg - G[0], Yg - G[1])
                  <= L + 2 * g.dxy_m)
        active = np.broadcast_to(inside[:, :, None], (x.size, y.size, psi.size))
    return _Level(x, y, psi, delta, active)


def _tube_level(p: Problem, path: np.ndarray, t_path: np.ndarray, h_xy: float, h_psi: float,
                h_delta: float, w_xy: float, w_psi: float, w_delta: float) -> _Level:
    """Level of spacings h_* on the tube of half-widths w_* around ``path`` (6, K) (times
    ``t_path``); ``t_cell`` of the level is the time of each cell's nearest path point."""
    # densify the path so that its points are closer than half a new cell
    seg = np.hypot(np.diff(path[3]), np.diff(path[4]))
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(2, int(math.ceil(s[-1] / (0.5 * h_xy))) + 1)
    sq = np.linspace(0.0, s[-1], n)
    px, py = np.interp(sq, s, path[3]), np.interp(sq, s, path[4])
    pp, pd = np.interp(sq, s, path[2]), np.interp(sq, s, path[5])
    pt = np.interp(sq, s, t_path)
    x = _axis(px.min() - w_xy, px.max() + w_xy, h_xy, p.Xf[3])
    y = _axis(py.min() - w_xy, py.max() + w_xy, h_xy, p.Xf[4])
    psi = _axis(pp.min() - w_psi, pp.max() + w_psi, h_psi, p.Xf[2])
    lo_d = int(math.floor((pd.min() - w_delta) / h_delta + 1e-9))
    hi_d = int(math.ceil((pd.max() + w_delta) / h_delta - 1e-9))
    delta = h_delta * np.arange(min(lo_d, 0), max(hi_d, 0) + 1)
    # (x, y, psi) cells within the tube: Chebyshev distance <= 1 in units of the widths
    tree = cKDTree(np.column_stack([px / w_xy, py / w_xy, pp / w_psi]))
    Xg, Yg = np.meshgrid(x, y, indexing="ij")
    xy_tree = cKDTree(np.column_stack([px, py]))
    dxy, _ = xy_tree.query(np.column_stack([Xg.ravel(), Yg.ravel()]), p=np.inf,
                           distance_upper_bound=w_xy * (1 + 1e-9))
    near = np.flatnonzero(np.isfinite(dxy))
    active = np.zeros((x.size * y.size, psi.size), dtype=bool)
    t_near = np.zeros((x.size * y.size, psi.size))
    if near.size:
        qx = np.repeat(Xg.ravel()[near], psi.size) / w_xy
        qy = np.repeat(Yg.ravel()[near], psi.size) / w_xy
        qp = np.tile(psi, near.size) / w_psi
        d3, i3 = tree.query(np.column_stack([qx, qy, qp]), p=np.inf,
                            distance_upper_bound=1.0 + 1e-9)
        active[near] = np.isfinite(d3).reshape(near.size, psi.size)
        t_near[near] = pt[np.minimum(i3, pt.size - 1)].reshape(near.size, psi.size)
    return _Level(x, y, psi, delta, active.reshape(x.size, y.size, psi.size), t_near)


def _lag_gains(p: Problem) -> tuple[float, float]:
    """First-order correction of the quasi-steady (V, r) for a steer rate u.

    With ``z = (V, r)``, ``dz/dt = A z + b delta`` (eq. 3-11) and ``delta' = u``, the slow
    manifold is ``z = -A^-1 b delta - A^-2 b u + O(u')`` (singular perturbation): while the
    steer ramps, V and r lag their steady values by ``A^-2 b u``. At 7.8 m/s and u = 0.5
    rad/s that lag is ~0.2 rad/s of yaw rate, a third of the turn; without it the grid's
    paths turn earlier than the full model does.
    """
    A, b = p.coef.A2, p.coef.B2
    c = -np.linalg.solve(A, np.linalg.solve(A, b))
    return float(c[0]), float(c[1])


def _gains(p: Problem) -> tuple[float, float, float, float, float]:
    """(gV, gr, cV, cr, a1): the quasi-steady gains, the lag gains of the reduced model and
    the first axle's distance (the vehicle coefficients are computed once per level, not
    once per transition)."""
    gV, gr = p.coef.steady_state_gains()
    cV, cr = _lag_gains(p)
    return gV, gr, cV, cr, float(p.coef.a1)


def _reduced_step(p: Problem, x, y, psi, dm, dt, u=0.0, gains=None, trig=None):
    """Midpoint step of the quasi-steady reduced model at mean steer ``dm`` and steer rate
    ``u``; returns next (x, y, psi) and the midpoint state used by the stage cost.

    ``gains``: :func:`_gains` (computed if None); ``trig``: (cos psi, sin psi) if known
    (the midpoint heading's cosine then costs two products instead of a cosine per cell)."""
    gV, gr, cV, cr, a1 = gains or _gains(p)
    r = gr * dm + cr * u
    V = gV * dm + cV * u
    lat = V + a1 * r
    a = 0.5 * dt * r
    psim = psi + a
    if trig is None:
        c, s = np.cos(psim), np.sin(psim)
    else:
        ca, sa = np.cos(a), np.sin(a)
        c, s = trig[0] * ca - trig[1] * sa, trig[1] * ca + trig[0] * sa
    vx, vy = p.U * c - lat * s, p.U * s + lat * c
    xm, ym = x + 0.5 * dt * vx, y + 0.5 * dt * vy
    return x + dt * vx, y + dt * vy, psi + dt * r, (V, r, psim, xm, ym, dm)


def _n_sub(p: Problem, dt: float) -> int:
    """Simpson sub-intervals of a stage for the repulsors: points at most 1 m and half the
    narrowest repulsor sigma apart, so that no obstacle fits between two cost samples."""
    sig = [1.0] + [0.5 * s for s in p.obstacles[:, 2]] + [0.5 * s for s in p.borders[:, 4]]
    n = int(math.ceil(p.U * dt / min(sig)))
    return max(2, n + n % 2)


def _repulsors(p: Problem) -> list[tuple[Problem, np.ndarray, float]]:
    """Each repulsor as a one-repulsor problem (for :func:`~.model.potential`), with its
    centre or segment end points (k, 2) and its reach: beyond 6 sigma (c >= 1) its field is
    below W exp(-18) = 1.5e-8 W, so cells farther than a stage plus that never see it."""
    none_o, none_b = np.zeros((0, 4)), np.zeros((0, 6))
    out = []
    for o in p.obstacles:
        out.append((replace(p, obstacles=o[None, :], borders=none_b, W_A=0.0),
                    o[None, :2], 6.0 * o[2] * max(1.0, 1.0 / max(o[3], 1e-3))))
    for b in p.borders:
        out.append((replace(p, obstacles=none_o, borders=b[None, :], W_A=0.0),
                    np.array([b[0:2], b[2:4]]), 6.0 * b[4] * max(1.0, 1.0 / max(b[5], 1e-3))))
    return out


def _seg_dist(x, y, P):
    """Distance from (x, y) to the point (P (1, 2)) or the segment (P (2, 2))."""
    if P.shape[0] == 1:
        return np.hypot(x - P[0, 0], y - P[0, 1])
    d = P[1] - P[0]
    t = np.clip(((x - P[0, 0]) * d[0] + (y - P[0, 1]) * d[1]) / max(d @ d, 1e-12), 0, 1)
    return np.hypot(x - P[0, 0] - t * d[0], y - P[0, 1] - t * d[1])


def _stage_cost(p: Problem, x, y, psi, dm, dt, u, n_sub, gains=None, trig=None, reps=None):
    """dt * L of one stage without the control term (added per control): the V, r and
    delta terms at the step's midpoint, the position terms by Simpson's rule along the
    step: the smooth ones (x^2, y^2, psi^2 weights and the attractor) on 2 intervals
    (Simpson is exact for cubics; more if the attractor's sigma is under two steps), each repulsor
    on ``n_sub`` intervals and only on the cells whose step comes within its reach (a
    stage can be 8 m long; a coarse rule steps over obstacles)."""
    gains = gains or _gains(p)
    reps = _repulsors(p) if reps is None else reps
    V, r, *_ = _reduced_step(p, x, y, psi, dm, dt, u, gains, trig)[3]
    Q = p.Q
    L = Q[0] * V**2 + Q[1] * r**2 + Q[5] * dm**2

    def sample(frac):
        if frac == 0.0:
            return x, y, psi
        return _reduced_step(p, x, y, psi, dm, dt * frac, u, gains, trig)[:3]

    smooth = 0.0
    plain = replace(p, obstacles=np.zeros((0, 4)), borders=np.zeros((0, 6)))
    n_s = int(math.ceil(p.U * dt / (0.5 * p.sigma_A))) if p.W_A > 0 else 2
    n_s = max(2, n_s + n_s % 2)
    for k in range(n_s + 1):
        wk = 1.0 if k in (0, n_s) else (4.0 if k % 2 else 2.0)
        xs, ys, ps = sample(k / n_s)
        smooth = smooth + wk * (Q[2] * ps**2 + Q[3] * xs**2 + Q[4] * ys**2
                                + potential(plain, xs, ys, NP))
    total = dt * (L + smooth / (3.0 * n_s))
    if not reps:
        return total
    shape = np.broadcast(x, y, psi, dm, u).shape
    total = np.broadcast_to(total, shape).astype(float)
    xb, yb = np.broadcast_to(x, shape), np.broadcast_to(y, shape)
    reach_step = p.U * dt * 1.05 + 1e-9
    samples = [sample(k / n_sub) for k in range(n_sub + 1)] if total.size <= 4096 else None
    for q, P, reach in reps:
        near = np.flatnonzero((_seg_dist(xb, yb, P) <= reach + reach_step).ravel())
        if near.size == 0:
            continue
        acc = 0.0
        if samples is None:  # the cells near this repulsor only
            sub = [np.broadcast_to(v, shape).ravel()[near] if np.ndim(v) else v
                   for v in (x, y, psi, dm, u)]
            tr = None if trig is None else tuple(
                np.broadcast_to(v, shape).ravel()[near] for v in trig)
        for k in range(n_sub + 1):
            wk = 1.0 if k in (0, n_sub) else (4.0 if k % 2 else 2.0)
            if samples is not None:
                xs, ys = (np.broadcast_to(v, shape).ravel()[near] for v in samples[k][:2])
            elif k:
                xs, ys = _reduced_step(p, sub[0], sub[1], sub[2], sub[3], dt * k / n_sub,
                                       sub[4], gains, tr)[:2]
            else:
                xs, ys = sub[0], sub[1]
            acc = acc + wk * potential(q, xs, ys, NP)
        flat = total.reshape(-1)
        flat[near] += dt * acc / (3.0 * n_sub)
    return total


def _next_cells(p: Problem, lev: _Level, dm: float, dt: float, u: float, gains):
    """The reduced model's step from every cell of the level (:func:`_reduced_step`): the
    displacement depends only on the heading node, so it is computed per node and gathered."""
    z = np.zeros(lev.psi.size)
    dx, dy, pn, _mid = _reduced_step(p, z, z, lev.psi, dm, dt, u, gains)
    return lev.X + dx[lev.ip], lev.Y + dy[lev.ip], pn[lev.ip]


def _stage_cost_level(p: Problem, lev: _Level, dm: float, dt: float, u: float, n_sub: int,
                      gains, reps) -> np.ndarray:
    """:func:`_stage_cost` on every cell of the level for one (mean steer, steer rate) pair.

    The same sums, computed faster (profiled: the stage costs were 55 % of a DP solve): a
    point at a fraction of the reduced model's step is the cell's position plus a
    displacement that depends only on the cell's heading node, so the displacements are
    computed once per node (a few dozen trigonometric evaluations instead of one per cell)
    and gathered; the V, r, delta terms are one number per pair; zero weights are skipped.
    """
    gV, gr, cV, cr, _a1 = gains
    r, V = gr * dm + cr * u, gV * dm + cV * u
    Q = p.Q
    L = float(Q[0] * V**2 + Q[1] * r**2 + Q[5] * dm**2)
    ip, X, Y = lev.ip, lev.X, lev.Y
    zero = np.zeros(lev.psi.size)

    def disp(frac):
        """(dx, dy, psi) per heading node at ``frac`` of the step."""
        if frac == 0.0:
            return zero, zero, lev.psi
        return _reduced_step(p, zero, zero, lev.psi, dm, dt * frac, u, gains)[:3]

    n_s = int(math.ceil(p.U * dt / (0.5 * p.sigma_A))) if p.W_A > 0 else 2
    n_s = max(2, n_s + n_s % 2)
    smooth = np.zeros(lev.n)
    ax, ay = p.goal_xy
    for k in range(n_s + 1):
        wk = 1.0 if k in (0, n_s) else (4.0 if k % 2 else 2.0)
        dx, dy, ps = disp(k / n_s)
        node = Q[2] * ps**2  # the heading term per node
        xs, ys = X + dx[ip], Y + dy[ip]
        term = node[ip] if Q[2] != 0.0 else 0.0
        if Q[3] != 0.0:
            term = term + Q[3] * xs**2
        if Q[4] != 0.0:
            term = term + Q[4] * ys**2
        if p.W_A > 0.0:  # the attractor (model.potential without repulsors)
            term = term + p.W_A * (1.0 - np.exp(-((xs - ax) ** 2 + (ys - ay) ** 2)
                                                / (2.0 * p.sigma_A**2)))
        smooth += wk * term
    total = dt * (L + smooth / (3.0 * n_s))
    reach_step = p.U * dt * 1.05 + 1e-9
    samples = [disp(k / n_sub)[:2] for k in range(n_sub + 1)] if reps else []
    for q, P, reach in reps:
        near = np.flatnonzero(_seg_dist(X, Y, P) <= reach + reach_step)
        if near.size == 0:
            continue
        xn, yn, ipn = X[near], Y[near], ip[near]
        acc = np.zeros(near.size)
        for k, (dx, dy) in enumerate(samples):
            wk = 1.0 if k in (0, n_sub) else (4.0 if k % 2 else 2.0)
            acc += wk * potential(q, xn + dx[ipn], yn + dy[ipn], NP)
        total[near] += dt * acc / (3.0 * n_sub)
    return total


def _terminal(p: Problem, g: DPGrid, x, y, psi, delta):
    """Terminal cost h (eq. 5-3/5-10): quadratic in the goal-pose error."""
    return g.W_terminal * ((x - p.Xf[3]) ** 2 + (y - p.Xf[4]) ** 2
                           + (_ELL * (psi - p.Xf[2])) ** 2 + (_ELL * delta) ** 2)


class _Failed(Exception):
    """A level's path reached an edge of its grid (``edges`` names them) or found none."""

    def __init__(self, edges):
        super().__init__(", ".join(edges))
        self.edges = set(edges)


def _crosses(x0, y0, x1, y1, rays) -> np.ndarray:
    """Whether the straight steps (x0, y0) -> (x1, y1) cross any of the half-lines ``rays``
    ((ox, oy, dx, dy): from (ox, oy) along the unit vector (dx, dy)); a step that starts or
    ends on a ray counts as on its left (one side includes the line), so a path that only
    touches it does not cross it twice."""
    out = np.zeros(np.broadcast(x0, y0, x1, y1).shape, dtype=bool)
    for ox, oy, dx, dy in rays:
        s0 = dx * (y0 - oy) - dy * (x0 - ox)
        s1 = dx * (y1 - oy) - dy * (x1 - ox)
        sw = (s0 < 0.0) != (s1 < 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(sw, s0 / np.where(sw, s0 - s1, 1.0), 0.0)
        a = (x0 - ox) * dx + (y0 - oy) * dy + t * ((x1 - x0) * dx + (y1 - y0) * dy)
        out |= sw & (a >= 0.0)
    return out


def _transitions(p: Problem, lev: _Level, dt: float, n_u: int) -> dict:
    """The level's transitions per (steer node i, control j): the step from delta_i to
    delta_i+j at steer rate u_j (the mean steer and the lag correction both depend on the
    pair), as the interpolation rows of the next state and the stage cost (float32)."""
    t0 = time.perf_counter()
    nd = lev.delta.size
    du = (lev.delta[1] - lev.delta[0]) / dt
    shifts = range(-n_u, n_u + 1)
    ucost = {j: dt * p.R * (j * du) ** 2 for j in shifts}
    trans, nbytes = {}, 0
    nsub = _n_sub(p, dt)
    gains, reps = _gains(p), _repulsors(p)
    for i in range(nd):
        for j in shifts:
            k = i + j
            if 0 <= k < nd:
                dm = 0.5 * (lev.delta[i] + lev.delta[k])
                xn, yn, pn = _next_cells(p, lev, dm, dt, j * du, gains)
                idx, w = lev.corners8(xn, yn, pn)
                c = (_stage_cost_level(p, lev, dm, dt, j * du, nsub, gains, reps)
                     + ucost[j]).astype(np.float32)
                trans[i, j] = (idx, w, c)
                nbytes += idx.nbytes + w.nbytes + c.nbytes
    return {"key": (id(lev), dt, n_u), "trans": trans, "nbytes": nbytes, "du": du,
            "ucost": ucost, "nsub": nsub, "gains": gains, "reps": reps,
            "time_s": time.perf_counter() - t0}


def _barred(p: Problem, lev: _Level, tr: dict, dt: float, rays) -> dict:
    """The transitions ``tr`` with every step that crosses one of ``rays`` forbidden (its
    stage cost ``_BIG``): the value function of the paths that pass each ray's obstacle on
    the other side (see :func:`_other_classes`). The step is the chord of the reduced
    model's step (a stage is at most a few cells long, the obstacle's sigma wider)."""
    out = {}
    for (i, j), (idx, w, c) in tr["trans"].items():
        dm = 0.5 * (lev.delta[i] + lev.delta[i + j])
        xn, yn, _pn = _next_cells(p, lev, dm, dt, j * tr["du"], tr["gains"])
        out[i, j] = (idx, w, np.where(_crosses(lev.X, lev.Y, xn, yn, rays),
                                      np.float32(_BIG), c))
    return out


def _solve_level(p: Problem, g: DPGrid, lev: _Level, dt_nominal: float, tol: float,
                 n_u: int, T: float | None = None, tau: float | None = None,
                 cache: dict | None = None, rays=()):
    """Backward recursion (eq. 5-13) and forward pass on one level.

    ``T``: horizon (default: the problem's tf; None = free final time). ``tau``: on a tube
    level, stage k computes only the cells whose nearest previous-level point is within
    ``tau`` seconds of t_k (a tube in time as well as in space). ``cache``: a dict that keeps
    the level's transitions (:func:`_transitions`) for another pass on the same level.
    ``rays``: half-lines no step may cross (:func:`_barred`; the backward and the forward
    pass both).
    Returns (t_s, X (6, K), u (K-1,), J_grid, sweeps, stats); raises :class:`_Failed`.
    """
    t0 = time.perf_counter()
    T = p.tf if T is None else T
    free = T is None
    dt = dt_nominal
    N = None
    if not free:
        N = max(1, int(round(T / dt)))
        dt = T / N  # whole number of stages in the fixed final time
    nd = lev.delta.size
    shifts = range(-n_u, n_u + 1)
    if cache is not None and cache.get("key") == (id(lev), dt, n_u):
        tr = cache
        t_trans = 0.0
    else:
        tr = _transitions(p, lev, dt, n_u)
        t_trans = tr["time_s"]
        if cache is not None:
            cache.clear()
            cache.update(tr)
    du, ucost, nsub, gains, reps = (tr[k] for k in ("du", "ucost", "nsub", "gains", "reps"))
    nbytes = tr["nbytes"]
    tb = time.perf_counter()
    trans = _barred(p, lev, tr, dt, rays) if rays else tr["trans"]
    t1 = time.perf_counter()
    t_trans += t1 - tb
    # values in float32: J is 1e1..1e3 and the forbidden value 1e12 (float32 keeps 7 digits,
    # far below the grid's own error; halves the memory and the traffic of the gathers)
    H = np.full((nd, lev.n + 1), _BIG, dtype=np.float32)
    for i in range(nd):
        H[i, :-1] = _terminal(p, g, lev.X, lev.Y, lev.P, lev.delta[i])

    def bellman(Vnext, out, sub=slice(None)):
        """One stage of eq. 5-13 into ``out`` on the cells ``sub`` (a contiguous slice): per
        (steer node, control), the precomputed interpolation rows times the next values
        (a sparse product) plus the stage cost, minimised over the controls."""
        a, b, _ = sub.indices(lev.n)
        if b <= a:
            return out
        for (i, j), (idx, w, c) in trans.items():
            row = out[i, a:b]
            np.minimum(row, c[a:b] + _matvec(idx, w, Vnext[i + j], a, b), out=row)
        return out

    def stage_cells(k):
        if tau is None or lev.t_cell is None:
            return slice(None)
        t = k * dt
        return slice(int(np.searchsorted(lev.t_cell, t - tau, "left")),
                     int(np.searchsorted(lev.t_cell, t + tau, "right")))

    if free:
        Vf = H.copy()
        change = math.inf
        for sweeps in range(1, g.max_sweeps + 1):
            Vn = bellman(Vf, H.copy())  # stopping is allowed at every stage: min(h, ...)
            finite = Vn < 0.5 * _BIG
            change = float(np.max(np.abs(Vn[finite] - Vf[finite]))) if finite.any() else 0.0
            Vf = Vn
            if change < tol * max(1.0, float(np.min(Vn))):
                break
        else:
            raise PlanningError("not_converged", f"DP value iteration did not converge in "
                                f"{g.max_sweeps} sweeps (last change {change:.3g})")
        stage_value = lambda _k: Vf  # noqa: E731
        nbytes += 3 * Vf.nbytes
    else:
        values = [H]
        V = H
        for k in range(N - 1, -1, -1):
            V = bellman(V, np.full_like(H, _BIG), stage_cells(k))
            values.append(V)
        values.reverse()  # values[k] = cost-to-go with N - k stages left
        sweeps = N
        stage_value = lambda k: values[k]  # noqa: E731
        nbytes += sum(v.nbytes for v in values) + 2 * H.nbytes
    t_back = time.perf_counter() - t1
    t2 = time.perf_counter()

    # forward pass on the full model
    i = int(np.argmin(np.abs(lev.delta - p.X0[5])))

    def values_at(V, ks, xq, yq, pq):
        idx, w = lev.corners(np.atleast_1d(xq), np.atleast_1d(yq), np.atleast_1d(pq))
        v = V[np.asarray(ks)[None, :], idx].astype(float)
        a = v[0::2] * (1 - w[2]) + v[1::2] * w[2]
        b = a[0::2] * (1 - w[1]) + a[1::2] * w[1]
        return b[0] * (1 - w[0]) + b[1] * w[0]

    V_start = float(values_at(stage_value(0), [i], p.X0[3], p.X0[4], p.X0[2])[0])
    if V_start >= _INFEASIBLE:
        raise _Failed(["start"])
    X = p.X0.astype(float).copy()
    ts, Xs, us, js_used = [0.0], [X.copy()], [], [0]
    n_max = int(g.max_sweeps) if free else N
    sub = max(1, int(math.ceil(dt / 0.02)))
    for stage in range(n_max):
        Vnext = stage_value(stage + 1)
        js = np.array([j for j in shifts if 0 <= i + j < nd])
        ks = i + js
        dms = 0.5 * (lev.delta[i] + lev.delta[ks])
        xn, yn, pn, mid = _reduced_step(p, X[3], X[4], X[2], dms, dt, js * du, gains)
        c = (_stage_cost(p, X[3], X[4], X[2], dms, dt, js * du, nsub, gains, None, reps)
             + np.array([ucost[j] for j in js])
             + values_at(Vnext, ks, xn, yn, pn))
        if rays:
            c = np.where(_crosses(X[3], X[4], xn, yn, rays), _BIG, c)
        b = int(np.argmin(c))
        best_j, best_c = int(js[b]), float(c[b])
        if free:
            stop_cost = float(_terminal(p, g, X[3], X[4], X[2], lev.delta[i]))
            if stop_cost <= best_c:
                # last, partial stage: coast (u = 0) for the fraction of dt that brings the
                # pose closest to the goal (the free final time need not be a multiple of dt)
                tau = np.linspace(0.0, dt, 81)[1:]
                xt, yt, pt, _ = _reduced_step(p, X[3], X[4], X[2], lev.delta[i], tau)
                h_tau = _terminal(p, g, xt, yt, pt, lev.delta[i])
                mi = int(np.argmin(h_tau))
                if h_tau[mi] < stop_cost:
                    X = rk4_step(p, X, 0.0, float(tau[mi]),
                                 substeps=max(1, int(math.ceil(tau[mi] / 0.02))))
                    us.append(0.0)
                    ts.append(ts[-1] + float(tau[mi]))
                    Xs.append(X.copy())
                break
        if best_c >= 0.5 * _BIG:
            raise _Failed(["forward"])
        u = best_j * du
        js_used.append(best_j)
        X = rk4_step(p, X, u, dt, substeps=sub)
        X[5] = lev.delta[i + best_j]  # exact on the steer grid (removes round-off)
        i += best_j
        us.append(u)
        ts.append(ts[-1] + dt)
        Xs.append(X.copy())
    else:
        if free:
            raise PlanningError("goal_not_reached", "DP forward pass did not stop within "
                                f"{n_max} stages")
    if not us:
        raise PlanningError("infeasible", "DP forward pass stopped at the start")
    stats = {**lev.info(), "dt_s": dt, "stages": len(us), "sweeps": sweeps,
             "n_controls": len(shifts), "u_max_radps": n_u * du,
             # the control range binds (more than one stage at the largest step) and can grow
             "u_saturated": bool(np.sum(np.abs(js_used) >= n_u) >= 2 and n_u < _NU_MAX),
             "J_grid": V_start, "memory_mb": nbytes / 2**20,
             "transitions_time_s": t_trans, "backward_time_s": t_back,
             "forward_time_s": time.perf_counter() - t2, "time_s": time.perf_counter() - t0}
    return np.array(ts), np.array(Xs).T, np.array(us), V_start, sweeps, stats


def _edges_touched(lev: _Level, X: np.ndarray, tube_path=None, widths=None) -> list[str]:
    """Which edges of the level's grid the path X (6, K) reaches (within one cell): "xy",
    "psi" (box levels) or "tube" (refined levels), and "delta" (the steer range)."""
    out = []
    hx, hp = lev.x[1] - lev.x[0], lev.psi[1] - lev.psi[0]
    if tube_path is None:
        if (X[3].min() < lev.x[0] + hx or X[3].max() > lev.x[-1] - hx
                or X[4].min() < lev.y[0] + hx or X[4].max() > lev.y[-1] - hx):
            out.append("xy")
        if X[2].min() < lev.psi[0] + hp or X[2].max() > lev.psi[-1] - hp:
            out.append("psi")
    else:
        w_xy, w_psi = widths
        tree = cKDTree(np.column_stack([tube_path[3] / w_xy, tube_path[4] / w_xy,
                                        tube_path[2] / w_psi]))
        d, _ = tree.query(np.column_stack([X[3] / w_xy, X[4] / w_xy, X[2] / w_psi]), p=np.inf)
        if d.max() > 1.0 - max(hx / w_xy, hp / w_psi):
            out.append("tube")
    hd = lev.delta[1] - lev.delta[0]
    if X[5].min() < lev.delta[0] + 0.5 * hd or X[5].max() > lev.delta[-1] - 0.5 * hd:
        out.append("delta")
    return out


def _obstacle_rays(p: Problem, X: np.ndarray, h: float) -> list[tuple[int, float, tuple]]:
    """For every obstacle the path X (6, K) passes: (index, closest distance [m], the ray from
    its centre through the path's closest point), closest first. Not for an obstacle that a
    path of the horizon's length cannot come within 3 sigma of (as :func:`_coarse_level`),
    that the path is closest to at one of its ends (it does not pass it), or whose line
    through that point comes within a cell ``h`` of the start or the goal (its two sides
    are not then two routes)."""
    S, G = p.X0[3:5], p.Xf[3:5]
    L = p.U * p.tf if p.tf is not None else None
    P = X[3:5].T
    A, AB = P[:-1], np.diff(P, axis=0)
    out = []
    for i, (ox, oy, sig, _c) in enumerate(p.obstacles):
        O = np.array([ox, oy])
        if L is not None and np.hypot(*(O - S)) + np.hypot(*(O - G)) > L + 6 * sig:
            continue
        t = np.clip(np.einsum("kj,kj->k", O - A, AB) / np.maximum(
            np.einsum("kj,kj->k", AB, AB), 1e-12), 0.0, 1.0)
        Q = A + t[:, None] * AB
        dist = np.hypot(*(Q - O).T)
        k = int(np.argmin(dist))
        if (k == 0 and t[k] <= 0.0) or (k == len(A) - 1 and t[k] >= 1.0):
            continue
        v = Q[k] - O
        if np.hypot(*v) < 1e-6:  # through the centre: the side is the path's normal
            v = np.array([-AB[k, 1], AB[k, 0]])
        v = v / np.hypot(*v)
        if min(abs(v[0] * (E[1] - oy) - v[1] * (E[0] - ox)) for E in (S, G)) < h:
            continue
        out.append((i, float(dist[k]), (float(ox), float(oy), float(v[0]), float(v[1]))))
    return sorted(out, key=lambda r: r[1])


def _class_of(X: np.ndarray, rays) -> tuple[int, ...]:
    """The path X's (6, K) class against the rays of :func:`_obstacle_rays`: per obstacle, the
    parity of its crossings of the opposite ray (0: the obstacle passed on the side of the
    path the rays were drawn from, 1: on the other side)."""
    x, y = X[3], X[4]
    return tuple(int(np.sum(_crosses(x[:-1], y[:-1], x[1:], y[1:], [(ox, oy, -dx, -dy)]))
                     % 2) for _i, _d, (ox, oy, dx, dy) in rays)


def _other_classes(p: Problem, g: DPGrid, lev: _Level, best, dt_nominal: float, tol: float,
                   n_u: int, cache: dict):
    """The DP's best path of each other obstacle-side class on the coarse level (see the
    module docstring, "Routes"): for each obstacle the best path passes, the recursion
    again with the ray from that obstacle through the best path's side barred (the other
    obstacles free), on the level's cached transitions. Returns (the distinct classes'
    results, ranked by their J_grid, at most ``classes - 1``; the report)."""
    t0 = time.perf_counter()
    h = float(lev.x[1] - lev.x[0])
    rays = _obstacle_rays(p, best[1], h)
    seen = {_class_of(best[1], rays)}
    found, rep = [], []
    for i, dist, ray in rays:
        row = {"obstacle": i, "best_path_distance_m": dist}
        rep.append(row)
        try:
            out = _solve_level(p, g, lev, dt_nominal, tol, n_u, cache=cache, rays=[ray])
        except (_Failed, PlanningError) as exc:
            row["result"] = f"no path on the other side: {exc}"
            continue
        cls = _class_of(out[1], rays)
        row.update(J_grid=out[3], sides=list(cls), time_s=out[5]["time_s"])
        if cls in seen:
            row["result"] = "a class found already"
            continue
        seen.add(cls)
        row["result"] = "new class"
        found.append((out[3], i, out, row))
    found.sort(key=lambda f: f[0])
    for _J, _i, _out, row in found[g.classes - 1:]:
        row["result"] = f"new class, not refined (classes = {g.classes})"
    return ([(i, out) for _J, i, out, _row in found[:g.classes - 1]],
            {"rays": [{"obstacle": i, "best_path_distance_m": d, "ray": list(r)}
                      for i, d, r in rays],
             "passes": rep, "time_s": time.perf_counter() - t0})


def _rollout(p: Problem, U: np.ndarray, dts: np.ndarray, h_max: float = 0.02,
             with_cost: bool = False):
    """n zoh control histories U (n, K) on stages dts (K,), integrated together on the full
    model (RK4, steps <= h_max) with the running cost (eq. 3-17..3-19).

    Returns (X_final (6, n), J (n,), clearance (n_obs + n_borders, K, n)): per stage, each
    obstacle's closest approach minus its sigma, then each border's [m] (< 0: collision)."""
    k = p.coef  # once, not per RK4 stage
    n = U.shape[0]
    X = np.repeat(p.X0.astype(float)[:, None], n, axis=1)
    J = np.zeros(n)
    nr = len(p.obstacles) + len(p.borders)
    clear = np.full((nr, len(dts), n), np.inf)

    def f(X, u):
        V, r, psi, _x, _y, delta = X
        lat = V + k.a1 * r
        c, s = np.cos(psi), np.sin(psi)
        return np.array([-k.a11 * V + k.a12 * r + k.b11 * delta,
                         k.a21 * V + k.a22 * r + k.b21 * delta, r,
                         k.U * c - lat * s, k.U * s + lat * c, u + 0 * V])

    def L(X, u):
        return running_cost(p, X, u) if with_cost else 0.0

    def gaps(X):
        out = [np.hypot(X[3] - rx, X[4] - ry) - sg for rx, ry, sg, _c in p.obstacles]
        out += [_seg_dist(X[3], X[4], np.array([b[0:2], b[2:4]])) - b[4] for b in p.borders]
        return np.array(out).reshape(nr, n)

    for kk, dt in enumerate(dts):
        sub = max(1, int(math.ceil(dt / h_max)))
        h = dt / sub
        u = U[:, kk]
        La = L(X, u)
        for _ in range(sub):
            k1 = f(X, u)
            X2 = X + 0.5 * h * k1
            k2 = f(X2, u)
            X3 = X + 0.5 * h * k2
            k3 = f(X3, u)
            X4 = X + h * k3
            k4 = f(X4, u)
            X = X + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            # the cost by the trapezoid rule on the steps (one potential evaluation per
            # step; at h <= 0.1 s and sigma >= 1 m its error is far below the grid's)
            Lb = L(X, u)
            J += 0.5 * h * (La + Lb)
            La = Lb
            if nr:
                clear[:, kk] = np.minimum(clear[:, kk], gaps(X))
    return X, J, clear


def _rollout_final(p: Problem, U: np.ndarray, dts: np.ndarray) -> np.ndarray:
    """Final states (6, n) of n zoh control histories U (n, K) with stage lengths dts (K,),
    integrated together (RK4, h <= 0.02 s)."""
    return _rollout(p, U, dts, 0.02)[0]


def _polish(p: Problem, g: DPGrid, t_s: np.ndarray, u: np.ndarray, clearance: bool = True,
            iterations: int = 12, n_basis: int | None = None, h: float = 0.02):
    """Obstacle-aware minimum-norm correction of the zoh controls u (K,) on the stages t_s
    (K+1,) that zeroes the final x, y, psi, delta errors on the full model.

    Gauss-Newton on a hat-function basis (``n_polish`` hats): each iteration integrates the
    current controls and their nb perturbations in one vectorised rollout (RK4, h <= 0.02
    s), then solves the small QP ``min |c + dc|^2`` subject to the linearised end errors = 0
    and, on every stage where an obstacle or border is within 1 sigma of the clearance
    margin (its sigma + 10 %), the linearised clearance >= that margin (SLSQP on the QP
    only: no rollouts inside). Without obstacles near the path it is the plain
    minimum-norm step. Returns (u_new, report dict); u_new is None if it did not converge.
    """
    from scipy.optimize import minimize

    dts = np.diff(t_s)
    K = u.size
    nb = min(n_basis or g.n_polish, K)
    tm = 0.5 * (t_s[1:] + t_s[:-1]) / t_s[-1]
    centers = np.linspace(0.0, 1.0, nb)
    width = 1.0 / (nb - 1)
    B = np.clip(1.0 - np.abs(tm[None, :] - centers[:, None]) / width, 0.0, None)  # (nb, K)
    scale = np.array([1.0, 1.0, _ELL, _ELL])
    sig = np.concatenate([p.obstacles[:, 2], p.borders[:, 4]])
    margin = 0.1 * sig[:, None]  # clearance kept beyond sigma [m]

    def err(Xf):
        return (Xf[[3, 4, 2, 5]] - p.Xf[[3, 4, 2, 5], None]) * scale[:, None]

    us = max(float(np.max(np.abs(u))), 1e-3)
    eps = 1e-3 * us
    c = np.zeros(nb)
    e0, n_active, best = None, 0, None
    for it in range(iterations):
        base = u + c @ B
        Ub = np.vstack([base[None, :], base[None, :] + eps * B])
        Xf, _J, cl = _rollout(p, Ub, dts, h)
        E = err(Xf)
        e = E[:, 0]
        if e0 is None:
            e0 = e.copy()
        gap = cl[:, :, 0] - margin if sig.size and clearance else np.zeros((0, K))
        if (np.hypot(e[0], e[1]) < 1e-3 and abs(e[2]) < 1e-3 * _ELL
                and abs(e[3]) < 1e-4 * _ELL and np.all(gap >= -1e-3)):
            du = c @ B
            return base, {"end_error_before_m": float(np.hypot(e0[0], e0[1])),
                          "heading_error_before_deg": math.degrees(e0[2] / _ELL),
                          "max_correction_radps": float(np.max(np.abs(du))),
                          "rms_correction_radps": float(np.sqrt(np.mean(du ** 2))),
                          "max_control_radps": us, "iterations": it,
                          "clearance_constraints_active": n_active,
                          "min_clearance_beyond_sigma_m": float(cl[:, :, 0].min())
                          if sig.size else None}
        if np.all(gap >= -1e-3) and (best is None or e @ e < best[0]):
            best = (float(e @ e), c.copy(), e.copy(), it)
        Jm = (E[:, 1:] - E[:, :1]) / eps  # (4, nb)
        dc = -np.linalg.lstsq(Jm, e, rcond=None)[0]
        act = (np.argwhere(gap < sig[:, None]) if sig.size and clearance
               else np.zeros((0, 2), int))
        if act.size:
            Gc = gap[act[:, 0], act[:, 1]]
            Gj = ((cl[act[:, 0], act[:, 1], 1:] - cl[act[:, 0], act[:, 1], :1]) / eps)
            lin = Gc + Gj @ dc
            if np.any(lin < 0.0):  # the plain step would cut into a margin: the QP
                n_active = max(n_active, int(np.sum(lin < 0.0)))
                qp = minimize(lambda d: float((c + d) @ (c + d)), dc,
                              jac=lambda d: 2.0 * (c + d), method="SLSQP",
                              constraints=[{"type": "eq", "fun": lambda d: e + Jm @ d,
                                            "jac": lambda d: Jm},
                                           {"type": "ineq", "fun": lambda d: Gc + Gj @ d,
                                            "jac": lambda d: Gj}],
                              options={"maxiter": 100, "ftol": 1e-12})
                dc = qp.x
        # backtracking on the merit |end error|^2 + 100 |margin violations|^2: the
        # clearance is a minimum over each stage, so its linearisation holds only nearby
        def merit(Ev, Gv):
            return float(Ev @ Ev + 100.0 * np.sum(np.minimum(Gv, 0.0) ** 2))

        m0 = merit(e, gap)
        for _ls in range(6):
            Xt, _Jt, clt = _rollout(p, (u + (c + dc) @ B)[None, :], dts, h)
            gt = clt[:, :, 0] - margin if gap.size else gap
            if merit(err(Xt)[:, 0], gt) < m0:
                break
            dc = 0.5 * dc
        c = c + dc
    rep = {"end_error_before_m": float(np.hypot(e0[0], e0[1])), "converged": False,
           "clearance_constraints_active": n_active}
    if best is not None:
        # not to 1 mm, but clear of every margin and within 5 cm / 0.5 deg: kept (the
        # planner's check is 0.2 m; the remaining error is reported)
        _m, cb, eb, itb = best
        rep.update(best_end_error_m=float(np.hypot(eb[0], eb[1])),
                   best_heading_error_deg=math.degrees(eb[2] / _ELL), iterations=itb)
        if np.hypot(eb[0], eb[1]) < 0.05 and abs(eb[2]) < math.radians(0.5) * _ELL \
                and abs(eb[3]) < 0.01 * _ELL:
            rep["converged"] = "to 5 cm / 0.5 deg"
            return u + cb @ B, rep
    return None, rep


def _final_intervals(g: DPGrid, T: float) -> int:
    """Intervals of the final refinement on a horizon T [s]: ``nlp_intervals`` doubled until
    an interval is at most ``nlp_max_interval_s`` (powers of two: few NLP structures to
    compile, :class:`~.direct.ParametricNlp`), at most 8x."""
    N = g.nlp_intervals
    while T / N > g.nlp_max_interval_s and N < 8 * g.nlp_intervals:
        N *= 2
    return N


def _refine_nlp(p: Problem, g: DPGrid, t_s: np.ndarray, X: np.ndarray, u: np.ndarray,
                inflate: float = 1.0, intervals: int | None = None,
                max_iter: int = 500):
    """End-constrained local refinement of the DP path (X (6, K) on t_s (K,), zoh u (K,)):
    the collocation NLP of eq. 3-13/3-19 with the final conditions of eq. 3-23 as
    constraints and the repulsor fields in the cost (:class:`~.direct.Transcription`, the
    NLP the direct method and the node's replan solve), started from the DP path (resampled
    on ``nlp_intervals`` intervals, :func:`~.direct.shifted_guess` with no shift; a free tf
    starts at the DP's final time). The DP chose the route (which side of each obstacle, when
    to turn) globally on its grid; this finds the nearest local optimum of the continuous
    problem, which meets the goal pose exactly (the grid's soft terminal cost cannot).

    ``inflate > 1``: first the same NLP with every obstacle's sigma times ``inflate``, then
    the problem's own from that solution (a continuation: see the module docstring,
    "Routes"; if the inflated solve fails, the plain one). ``intervals``: instead of
    ``nlp_intervals`` (the final solve on a long horizon, :func:`_final_intervals`).
    ``max_iter``: IPOPT's iteration limit of each solve (the other classes' seeds:
    ``nlp_class_max_iter``).

    Returns (t_s, X, u (K,), report) or (None, None, None, report) if IPOPT did not
    converge or the refined path comes within an obstacle's or border's sigma (then the
    caller keeps the DP path)."""
    from .direct import Transcription, shifted_guess
    from .evaluate import evaluate

    t0 = time.perf_counter()
    N = intervals or g.nlp_intervals
    rep = {"intervals": N}
    if inflate > 1.0 and len(p.obstacles):
        obs = p.obstacles.copy()
        obs[:, 2] *= inflate
        q = replace(p, obstacles=obs)
        try:
            guess = shifted_guess(q, t_s, X, u[:t_s.size - 1], 0.0, N)
            sol = Transcription(q, N, T_guess=guess.T_s, max_iter=max_iter).solve(guess)
            t_s, X, u = sol.t_s, sol.X, sol.u
            rep.update(inflate=inflate, J_inflated=sol.J, iterations_inflated=sol.iterations)
        except PlanningError as exc:
            rep.update(inflate=inflate, inflated=f"failed ({exc}): the plain refinement")
    try:
        guess = shifted_guess(p, t_s, X, u[:t_s.size - 1], 0.0, N)
        guess.label = "DP path"
        sol = Transcription(p, N, T_guess=guess.T_s, max_iter=max_iter).solve(guess)
    except PlanningError as exc:
        rep.update(accepted=False, reason=str(exc), time_s=time.perf_counter() - t0)
        return None, None, None, rep
    un = np.append(sol.u, sol.u[-1])
    ev = evaluate(p, sol.t_s, un, "zoh", h_max_s=0.02)
    cl = _rollout(p, sol.u[None, :], np.diff(sol.t_s), 0.02)[2]
    rep.update(J_nlp=sol.J, iterations=sol.iterations, tf_s=sol.T_s,
               end_error_m=ev.position_error_m,
               min_clearance_beyond_sigma_m=float(cl.min()) if cl.size else None,
               time_s=time.perf_counter() - t0)
    if ev.position_error_m > 0.1 or (cl.size and cl.min() < 0.0):
        rep.update(accepted=False, reason="refined path ends off the goal or within a sigma")
        return None, None, None, rep
    rep["accepted"] = True
    Xn = np.vstack([np.interp(sol.t_s, ev.t_s, ev.X[k]) for k in range(6)])
    return sol.t_s, Xn, un, rep


def solve_dp(p: Problem, grid: DPGrid | None = None, tol: float = 1e-6) -> DPSolution:
    """Solve the planning problem by DP (see the module docstring) and run the forward pass.

    Raises
    ------
    PlanningError
        ``infeasible`` if no grown grid holds a path from the start to the goal region,
        ``not_converged`` if value iteration hits ``max_sweeps``.
    """
    g = grid or DPGrid()
    t_start = time.perf_counter()
    levels, grows = [], []
    margin, psi_margin, dmax = g.margin_m, math.radians(g.psi_margin_deg), g.delta_max_rad
    n_u = g.n_u
    result = None
    cache0 = {}  # the coarse level's transitions, reused by the other classes' passes
    for attempt in range(g.max_grow + 1):
        lev = _coarse_level(p, g, margin, psi_margin, dmax)
        try:
            out = _solve_level(p, g, lev, g.step_cells * g.dxy_m / p.U, tol, n_u,
                               cache=cache0)
            edges = _edges_touched(lev, out[1]) + (["u"] if out[5]["u_saturated"] else [])
        except _Failed as exc:
            out, edges = None, sorted(exc.edges)
        levels.append({"level": 0, **(out[5] if out else lev.info()), "edges": edges})
        if not edges:
            result = out
            break
        if out is not None and attempt == g.max_grow:
            result = out  # the path is on the grid, only near an edge: keep it
            break
        grows.append({"level": 0, "edges": edges})
        general = bool({"start", "forward"} & set(edges))
        if general or "xy" in edges:
            margin *= 1.5
        if general or "psi" in edges:
            psi_margin = 1.5 * psi_margin + math.radians(g.dpsi_deg)
        if general or "delta" in edges:
            dmax = min(1.0, 1.5 * dmax)
        if general or "u" in edges:
            n_u = min(_NU_MAX, int(math.ceil(1.5 * n_u)))
    if result is None:
        raise PlanningError("infeasible", "DP: no stage sequence on the grid reaches the goal "
                            "region " + ("" if p.free_tf else f"in tf = {p.tf:g} s ")
                            + f"even after growing the grid {g.max_grow} times "
                            f"(last grid {levels[-1]['shape_delta_x_y_psi']}, edges "
                            f"{levels[-1]['edges']})")
    # the other obstacle-side classes (on the coarse level, before its transitions are
    # freed): only worth their passes when the NLP refinement can compare them
    alts, classes = [], None
    if g.refine_nlp and g.classes > 1 and len(p.obstacles):
        alts, classes = _other_classes(p, g, lev, result, g.step_cells * g.dxy_m / p.U, tol,
                                       n_u, cache0)
    cache0.clear()
    fine_level = 0
    coarser = []  # (level, its result) of the levels below the finest: seeds of the refinement
    for lvl in range(1, g.levels):
        prev_result = result
        f = 2.0 ** lvl
        h_xy, h_psi = g.dxy_m / f, math.radians(g.dpsi_deg) / f
        h_d = g.ddelta_rad / (f if g.refine_delta_dt else 1.0)
        dt_lvl = g.step_cells * (h_xy if g.refine_delta_dt else g.dxy_m) / p.U
        w = g.tube_cells
        t_prev, prev = result[0], result[1]
        # the horizon of the tube levels is the coarse path's final time (= tf when fixed;
        # for a free tf the cost is stationary in tf at the optimum, so fixing it at the
        # coarse estimate costs second order only)
        T, dt_prev = float(t_prev[-1]), result[5]["dt_s"]
        for attempt in range(g.max_grow + 1):
            w_xy, w_psi, w_d = w * 2 * h_xy, w * 2 * h_psi, w * 2 * g.ddelta_rad / 2 ** (lvl - 1)
            lev = _tube_level(p, prev, t_prev, h_xy, h_psi, h_d, w_xy, w_psi, w_d)
            try:
                out = _solve_level(p, g, lev, dt_lvl, tol, n_u, T=T,
                                   tau=w * dt_prev)
                edges = (_edges_touched(lev, out[1], prev, (w_xy, w_psi))
                         + (["u"] if out[5]["u_saturated"] else []))
            except _Failed as exc:
                out, edges = None, sorted(exc.edges)
            levels.append({"level": lvl, **(out[5] if out else lev.info()),
                           "tube_halfwidth_m_deg_rad_s": [w_xy, math.degrees(w_psi), w_d,
                                                          w * dt_prev],
                           "edges": edges})
            if not edges or (out is not None and attempt == g.max_grow):
                break
            grows.append({"level": lvl, "edges": edges})
            if out is not None and "tube" in edges:
                # the path moved to the tube's edge: iterate, a tube of the same width
                # around the new path (cheaper than widening it; the route is refined)
                t_prev, prev = out[0], out[1]
            elif set(edges) - {"u"}:
                w *= 1.5
            if "u" in edges or "start" in edges:
                n_u = min(_NU_MAX, int(math.ceil(1.5 * n_u)))
        if out is None:
            break  # keep the previous level's path (reported: fine_level < levels - 1)
        result, fine_level = out, lvl
        coarser.append((lvl - 1, prev_result))
    t_s, X, u, J_grid, sweeps, stats = result
    from .evaluate import evaluate

    # the DP's own path (the forward pass on the full model): its figures stay reported
    ev = evaluate(p, t_s, np.append(u, u[-1]), "zoh", h_max_s=0.02)
    refine, refined = None, False
    if g.refine_nlp:
        # from the finest level's path and from every coarser level's: a tube level can
        # move the path into another route (measured on two_obstacles_9kmh with 2 levels:
        # the coarse path's route refines to J*, the tube's to 1.027 J*), so the cheapest
        # refined path wins (each refinement 3-12 IPOPT iterations, 0.5-2 s at load 5)
        # the other classes' seeds by the continuation (they hug the obstacle they were
        # forced around; measured: refined plainly, both of generated_4's slipped back into
        # the best path's class); the best path's as before (its continuation was tried on
        # 4 scenarios: never cheaper, once 48 % dearer, fresh seed 402)
        seeds = ([(fine_level, None, t_s, X, u, 1.0)]
                 + [(lv, None, r[0], r[1], r[2], 1.0) for lv, r in coarser]
                 + [(0, i, r[0], r[1], r[2], g.nlp_inflate) for i, r in alts])
        tries, best = [], None
        for lv, flipped, ts_, X_, u_, f_inf in seeds:
            tr, Xr, ur, rep = _refine_nlp(p, g, ts_, X_, u_, f_inf, max_iter=(
                500 if flipped is None else g.nlp_class_max_iter))
            rep["seed_level"] = lv
            rep["seed_class"] = ("the DP's best path" if flipped is None else
                                 f"best path with obstacles[{flipped}] on the other side")
            tries.append(rep)
            if tr is not None and (best is None or rep["J_nlp"] < best[3]["J_nlp"]):
                best = (tr, Xr, ur, rep)
        refine = {"J_dp_path": ev.J, "end_error_dp_path_m": ev.position_error_m,
                  "tf_dp_path_s": float(t_s[-1]), "accepted": best is not None,
                  "seeds": tries, "time_s": float(sum(r["time_s"] for r in tries))}
        if best is not None:
            t_s, X, u = best[:3]
            u = u[:-1]
            refined = True
            refine.update(J_nlp=best[3]["J_nlp"], seed_level=best[3]["seed_level"],
                          seed_class=best[3]["seed_class"],
                          iterations=best[3]["iterations"])
            # the winner once more on intervals of at most nlp_max_interval_s (the
            # route is chosen; this is the zoh discretisation's error, see the docstring)
            Nf = _final_intervals(g, float(t_s[-1]))
            if Nf > g.nlp_intervals:
                tr, Xr, ur, rep = _refine_nlp(p, g, t_s, X, np.append(u, u[-1]),
                                              intervals=Nf)
                refine["final"] = rep
                refine["time_s"] += rep["time_s"]
                if tr is not None and rep["J_nlp"] <= best[3]["J_nlp"] * (1.0 + 1e-6):
                    t_s, X, u = tr, Xr, ur[:-1]
                    refine.update(J_nlp=rep["J_nlp"], intervals=Nf)
    polish = None
    if g.polish and not refined:
        # the fallback when the refinement is off or fails: obstacle-aware minimum-norm
        # correction (clearance constraints); kept only if every clearance stays >= sigma
        # on the 0.02 s replay (else the DP's own path, reported).
        # first the plain minimum-norm step (fast); if its path comes within sigma of a
        # repulsor, the clearance-constrained one; if neither holds, the DP's own path
        u_new, polish = _polish(p, g, t_s, u, clearance=False)
        ok = False
        if u_new is not None:
            cl = _rollout(p, u_new[None, :], np.diff(t_s), 0.02)[2]
            ok = cl.size == 0 or cl.min() >= 0.0
        if not ok and (len(p.obstacles) or len(p.borders)):
            # twice the hats (room to turn after passing the obstacle), RK4 at 0.05 s in
            # the iterations (stable to 0.14 s at the default vehicle's fastest mode),
            # the clearance checked at 0.02 s below
            u_new, polish = _polish(p, g, t_s, u, clearance=True, iterations=8,
                                    n_basis=2 * g.n_polish, h=0.05)
            if u_new is not None:
                cl = _rollout(p, u_new[None, :], np.diff(t_s), 0.02)[2]
                ok = cl.min() >= 0.0
        polish["constrained"] = bool(polish.get("clearance_constraints_active", 0)) or not ok
        if ok:
            u = u_new
            evp = evaluate(p, t_s, np.append(u, u[-1]), "zoh", h_max_s=0.02)
            X = np.vstack([np.interp(t_s, evp.t_s, evp.X[k]) for k in range(6)])
        else:
            polish["dropped"] = ("no correction within 12 iterations keeps every obstacle "
                                 "and border clearance >= sigma: the DP's own path")
    u = np.append(u, u[-1])
    elapsed = time.perf_counter() - t_start
    info = {**{k: v for k, v in stats.items()}, "settings": asdict(g),
            "description": g.describe(), "levels_used": fine_level + 1,
            "levels": levels, "grows": grows, "classes": classes, "polish": polish,
            "refine": refine,
            "n_states_total": int(sum(lv["n_states"] for lv in levels)),
            "memory_mb_peak_level": float(max(lv.get("memory_mb", 0.0) for lv in levels)),
            "time_s": elapsed}
    return DPSolution(t_s=t_s, X=X, u=u, J_grid=J_grid,
                      sweeps=sweeps, solve_time_s=elapsed, grid=info)

