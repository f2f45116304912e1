"""Model-predictive heading control at the actuator limit (beyond the thesis, issue 21).

Linear MPC on the identified ch.7 MISO model (the four G_i as one 8-state ZOH model,
:meth:`mwcv_msgs_py.plant_model.PlantModel.discretize`), with the four wheel commands as the decision
variables, the actuator limit as box constraints and an optional rate limit. Pieces:

* **Observer** - a steady-state Kalman filter on the model augmented with an integrating
  *output* disturbance d (``y = C x + d``) from the heading the node receives. Process noise
  enters through the inputs (``sigma_u`` per wheel: model error looks like a wrong command) and
  as a random walk of d; the measurement noise is ``sigma_y``. With one disturbance per measured
  output and a stable loop, any constant disturbance or static model error (e.g. a G_i's gain
  off by 20 %) leaves no steady-state error (offset-free tracking: at a steady state the
  innovation is zero, so the estimated output equals the measured one, and the target below
  puts the estimated output on the reference).
* **Target** - the steady state (x_s, u_s) with ``C x_s + d = r``: the heading change
  ``v = r - d`` (clipped to the reach ``||g||_1 U``) allocated min-max across the wheels like
  :mod:`.allocation` (``u_s = sign(g) v / ||g||_1``, the least largest command), so the held
  command is inside the box whenever the reference is reachable; ``x_s = (I - A)^-1 B u_s``.
* **QP** (OSQP, sparse, deviation variables ``x~ = x - x_s``, ``u~ = u - u_s``):
  ``min sum_{k<N} x~_k' Q x~_k + u~_k' R u~_k + du_k' S du_k + [x~_N; u~_{N-1}]' P [...]``
  subject to the model, ``|u_k| <= U`` and (optional) ``|du_k| <= rate dt``, with
  ``Q = q C'C`` (heading error weight), ``R = r I``, ``S = s I`` (``du_k = u_k - u_{k-1}``) and
  P the infinite-horizon cost of the same problem on the state ``[x~; u~_prev]`` (discrete
  Riccati equation with the cross term of the du penalty). So without active constraints the
  MPC is exactly that LQR (tested against scipy's DARE), and the horizon only has to cover the
  time the constraints are active. Built once; every step only the bounds and the linear term
  change (``update``), and OSQP warm-starts from the previous solution (its default).
* **Fallback** - a solve that is not ``solved`` (or ``solved inaccurate``), or that takes longer
  than ``time_budget_s`` (OSQP's own time limit plus the wall time of update + solve), gives
  the saturated ``alloc`` command for that step instead (:class:`.allocation.AllocatedPid`,
  restarted bumplessly from the last applied command when a fallback begins, plus the
  difference between that command and alloc's own allocation, decaying with
  :data:`FALLBACK_BLEND_S`, clipped to the box; with a rate limit its change is clipped to the
  limit too); ``fallbacks`` counts them. The observer always propagates the command that was applied.

The applied command is clipped to the box and the rate limit: OSQP meets constraints to its
tolerance (``eps_abs``), not exactly (the previous command is inside the box, so both hold).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy import linalg

from mwcv_msgs_py.plant_model import PlantModel

from .allocation import AllocatedPid, AllocGains, allocation_vector

_OK = (1, 2)  # OSQP_SOLVED, OSQP_SOLVED_INACCURATE
#: time constant of the fallback's bumpless transfer: the difference between the last MPC
#: command and alloc's allocation of the same steady heading decays with it [s]
FALLBACK_BLEND_S = 0.5


@dataclass
class MpcWeights:
    """MPC tuning (the node's ``mpc_*`` parameters; docs/controllers.md lists the defaults).

    horizon_steps : prediction horizon N [samples]
    q : weight of the squared heading error [1/deg^2]
    r : weight of each squared command deviation from the target u_s [1/unit^2]
    s : weight of each squared command change per sample [1/unit^2]
    rate_limit : max |u_i(k) - u_i(k-1)| / dt [unit/s] (0: none)
    sigma_u : observer: input noise per wheel [unit]
    sigma_d : observer: output-disturbance random walk per sample [deg]
    sigma_y : observer: heading measurement noise [deg]
    time_budget_s : a solve slower than this falls back to alloc [s] (inf: never late)
    max_iter : OSQP iteration cap (reaching it is a failed solve)
    eps : OSQP absolute and relative tolerance
    """

    horizon_steps: int = 40
    q: float = 1.0
    r: float = 1e-3
    s: float = 0.05
    rate_limit: float = 0.0
    sigma_u: float = 0.05
    sigma_d: float = 0.05
    sigma_y: float = 0.5
    time_budget_s: float = 0.005
    max_iter: int = 1000
    eps: float = 1e-4

    def __post_init__(self) -> None:
        if not (isinstance(self.horizon_steps, (int, np.integer)) and 1 <= self.horizon_steps <= 1000):
            raise ValueError(f"mpc horizon_steps must be an integer in [1, 1000], got {self.horizon_steps}")
        for name, lo_ok in (("q", False), ("r", True), ("s", True), ("rate_limit", True), ("sigma_u", True),
                            ("sigma_d", False), ("sigma_y", False), ("eps", False)):
            v = getattr(self, name)
            if not (np.isfinite(v) and (v >= 0.0 if lo_ok else v > 0.0)):
                raise ValueError(f"mpc {name} must be finite and {'>= 0' if lo_ok else '> 0'}, got {v}")
        if not self.time_budget_s > 0.0:
            raise ValueError(f"mpc time_budget_s must be > 0 (inf: never late), got {self.time_budget_s}")
        if not (isinstance(self.max_iter, (int, np.integer)) and self.max_iter >= 1):
            raise ValueError(f"mpc max_iter must be an integer >= 1, got {self.max_iter}")
        if self.r == 0.0 and self.s == 0.0:
            raise ValueError("mpc weights r and s cannot both be 0 (the QP would not be strictly convex in u)")


def kalman_gain(A: np.ndarray, B: np.ndarray, C: np.ndarray, w: MpcWeights) -> tuple[np.ndarray, np.ndarray]:
    """Observer model with an output disturbance and its steady-state Kalman gain (filter form).

    Returns (L, Ao) with Ao the augmented state matrix: ``z = [x; d]``, ``z+ = Ao z + [B; 0] u``,
    ``y = [C 1] z``; the update is ``z <- z_pred + L (y - [C 1] z_pred)``.
    """
    n = A.shape[0]
    Ao = np.block([[A, np.zeros((n, 1))], [np.zeros((1, n)), np.ones((1, 1))]])
    Co = np.hstack([C, np.ones((1, 1))])
    W = np.zeros((n + 1, n + 1))
    W[:n, :n] = w.sigma_u ** 2 * B @ B.T + 1e-12 * np.eye(n)
    W[n, n] = w.sigma_d ** 2
    V = np.array([[w.sigma_y ** 2]])
    Pp = linalg.solve_discrete_are(Ao.T, Co.T, W, V)  # a-priori covariance
    L = Pp @ Co.T @ np.linalg.inv(Co @ Pp @ Co.T + V)
    return L, Ao


def terminal_cost(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, S: np.ndarray):
    """Infinite-horizon cost and gain of the deviation problem on ``xi = [x~; u~_prev]``.

    Stage cost ``x~'Q x~ + u~'R u~ + (u~ - u~_prev)' S (u~ - u~_prev)`` with input u~; returns
    (P, K) with ``u~ = -K xi`` (scipy DARE with the cross term).
    """
    n, m = B.shape
    Aa = np.block([[A, np.zeros((n, m))], [np.zeros((m, n + m))]])
    Ba = np.vstack([B, np.eye(m)])
    Qa = linalg.block_diag(Q, S)
    Ra = R + S
    Na = np.vstack([np.zeros((n, m)), -S])  # cross term xi' Na u
    P = linalg.solve_discrete_are(Aa, Ba, Qa, Ra, s=Na)
    K = np.linalg.solve(Ra + Ba.T @ P @ Ba, Ba.T @ P @ Aa + Na.T)
    return P, K


class MpcController:
    """The ``mpc`` design: ``step(ref_deg, meas_deg) -> u (4,)`` like the other cores.

    Parameters
    ----------
    weights : MpcWeights
    dt_s : float
        Sample time [s] (the model is discretised at it).
    limit : float
        Actuator limit per wheel (``inf``: no box constraints).
    model : PlantModel
        The prediction and observer model (thesis Sec. 7.5 by default).
    fallback_gains : AllocGains
        The ``alloc`` design used on a failed or late solve.
    """

    def __init__(self, weights: MpcWeights, dt_s: float, limit: float = np.inf, model: PlantModel | None = None,
                 fallback_gains: AllocGains | None = None, solver: bool = True) -> None:
        if not (np.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s must be positive and finite, got {dt_s}")
        if not limit > 0.0:
            raise ValueError(f"limit must be > 0 (inf for none), got {limit}")
        self.w = weights
        self.dt_s = float(dt_s)
        self.limit = float(limit)
        model = model or PlantModel()
        self.A, self.B, self.C = model.discretize(self.dt_s)
        n, m, N = self.A.shape[0], 4, int(weights.horizon_steps)
        self.n, self.m, self.N = n, m, N
        self.g_dc = model.dc_gains()
        self.a = allocation_vector(self.g_dc, "minmax")
        self.reach_deg = float(np.sum(np.abs(self.g_dc)) * self.limit)
        self._Xs = np.linalg.solve(np.eye(n) - self.A, self.B)  # x_s = Xs u_s
        self.L, self.Ao = kalman_gain(self.A, self.B, self.C, weights)
        self.Q = weights.q * self.C.T @ self.C
        self.R = weights.r * np.eye(m)
        self.S = weights.s * np.eye(m)
        self.P, self.K_lqr = terminal_cost(self.A, self.B, self.Q, self.R, self.S)
        self._build_qp()
        self.fallback = AllocatedPid(fallback_gains or AllocGains(), self.dt_s, self.limit, model)
        self._fb_decay = float(np.exp(-self.dt_s / FALLBACK_BLEND_S))
        self._fb_offset = np.zeros(4)
        self.fallbacks = 0
        self.steps = 0
        self.last_solve_s = 0.0
        self.last_status = ""
        self.reset()
        if solver:  # (the linear analysis needs no solver)
            self._setup_solver()

    def _setup_solver(self) -> None:
        import osqp
        weights = self.w
        self._solver = osqp.OSQP()
        budget = weights.time_budget_s
        extra = {"time_limit": float(budget)} if np.isfinite(budget) else {}
        self._solver.setup(self.H, np.zeros(self._nu), self.G, self._l0.copy(), self._u0.copy(),
                           verbose=False, warm_starting=True, polishing=False, eps_abs=weights.eps,
                           eps_rel=weights.eps, max_iter=int(weights.max_iter), check_termination=5, **extra)

    # ------------------------------------------------------------------------------ the QP
    def _build_qp(self) -> None:
        """The condensed QP in U = [u~_0 .. u~_{N-1}] (the states eliminated with the model).

        The cost is first written on z = [x~_1 .. x~_N, U] (``_H_full``: 1/2 z' H z), then
        ``z = Mx x~_0 + Mu U`` gives ``1/2 U' Hc U + (Fx x~_0 + Fu u~_prev)' U``. Constraints
        ``G U in [l, u]``: the box (identity) and the optional rate limit (differences). Decision:
        condensed rather than sparse with the states as variables - 4N variables and a
        constraint matrix of at most 2 nonzeros per row keep OSQP's iterations cheap and few
        (measured here: about half the time per solve of the sparse form at N = 20).
        """
        n, m, N = self.n, self.m, self.N
        nx, nu = n * N, m * N
        ix = lambda k: slice(n * (k - 1), n * k)  # x~_k, k = 1..N  # noqa: E731
        iu = lambda k: slice(nx + m * k, nx + m * (k + 1))  # u~_k, k = 0..N-1  # noqa: E731
        H = np.zeros((nx + nu, nx + nu))
        for k in range(1, N):
            H[ix(k), ix(k)] += self.Q
        for k in range(N):
            H[iu(k), iu(k)] += self.R + self.S
        for k in range(1, N):  # (u_k - u_{k-1})' S (...) for k >= 1 (k = 0 uses the fixed u_{-1})
            H[iu(k - 1), iu(k - 1)] += self.S
            H[iu(k), iu(k - 1)] -= self.S
            H[iu(k - 1), iu(k)] -= self.S
        # terminal [x~_N; u~_{N-1}]' P [...]
        idx = np.r_[np.arange(n * (N - 1), n * N), np.arange(nx + m * (N - 1), nx + m * N)]
        H[np.ix_(idx, idx)] += self.P
        Hf = sp.csr_matrix(2.0 * H)  # block-banded: sparse products below
        Mx = np.zeros((nx + nu, n))
        Mu = np.zeros((nx + nu, nu))
        for k in range(1, N + 1):
            Mx[ix(k)] = self.A if k == 1 else self.A @ Mx[ix(k - 1)]
            if k > 1:
                Mu[ix(k), :] = self.A @ Mu[ix(k - 1), :]
            Mu[ix(k), m * (k - 1):m * k] = self.B
        Mu[nx:, :] = np.eye(nu)
        self._Mx, self._Mu, self._H_full = Mx, Mu, Hf
        HfMu = np.asarray(Hf @ Mu)
        Hc = Mu.T @ HfMu
        self.Hc = 0.5 * (Hc + Hc.T)
        self.Fx = HfMu.T @ Mx
        self.Fu = np.zeros((nu, m))
        self.Fu[:m] = -2.0 * self.S
        self.H = sp.csc_matrix(np.triu(self.Hc))  # OSQP: 1/2 U' Hc U, upper triangle
        rows = [sp.identity(nu, format="csc")]  # box
        self._rate = self.w.rate_limit > 0.0
        if self._rate:
            D = sp.identity(nu, format="lil")
            for k in range(1, N):
                D[m * k:m * (k + 1), m * (k - 1):m * k] = -np.eye(m)
            rows.append(D.tocsc())
        self.G = sp.vstack(rows, format="csc")
        self._nx, self._nu = nx, nu
        big = 1e9  # OSQP's infinity is 1e30; finite and large keeps the scaling sane
        lim = self.limit if np.isfinite(self.limit) else big
        self._l0 = np.concatenate([-lim * np.ones(nu)] + ([-big * np.ones(nu)] if self._rate else []))
        self._u0 = -self._l0
        self._box_lim = lim

    def _bounds(self, us: np.ndarray, up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bounds for the current step: target u_s, previous command up (absolute)."""
        m, N, nu = self.m, self.N, self._nu
        l, u = self._l0.copy(), self._u0.copy()
        tile = np.tile(us, N)
        l[:nu] = -self._box_lim - tile
        u[:nu] = self._box_lim - tile
        if self._rate:
            du = self.w.rate_limit * self.dt_s
            l[nu:nu + m] = up - us - du
            u[nu:nu + m] = up - us + du
            l[nu + m:] = -du
            u[nu + m:] = du
        return l, u

    def _linear_term(self, x0: np.ndarray, us: np.ndarray, up: np.ndarray) -> np.ndarray:
        return self.Fx @ x0 + self.Fu @ (up - us)

    def _shifted(self, x: np.ndarray, y: np.ndarray):
        """Warm start for the next step: the solution moved one sample on, the last repeated."""
        m = self.m
        sh = lambda v: np.r_[v[m:], v[-m:]]  # noqa: E731
        return sh(x), np.concatenate([sh(blk) for blk in np.split(y, y.size // self._nu)])

    # ------------------------------------------------------------------------------ stepping
    def reset(self) -> None:
        self.z = np.zeros(self.n + 1)  # a-posteriori [x; d] (after the update with y_k)
        self.u = np.zeros(4)
        self.saturated = False
        self.used_fallback = False
        self._fallback_active = False
        self._started = False
        self._warm = None
        self.fallback.reset()

    def reset_bumpless(self, u_applied, ref_deg: float, meas_deg: float) -> None:
        """Continue from ``u_applied`` held so far (the node calls this when fresh input returns).

        An observer that has run keeps its estimate and continues with ``u_applied`` as the last
        command: the next measurement update corrects it. Decision: re-initialising it at the
        steady state of the held command instead was tried in the mission, where the fused
        heading went stale in bursts in the middle of a turn; the wrong velocity states then
        turned the vehicle 40 deg the wrong way. Never started: the steady state of
        ``u_applied``, the measurement's difference to it in the disturbance."""
        u0 = np.asarray(u_applied, float).reshape(4).copy()
        if not self._started:
            x = self._Xs @ u0
            self.z = np.concatenate([x, [float(meas_deg) - float(self.C[0] @ x)]])
        self.u = u0
        self._started = True
        self._fallback_active = False
        self.fallback.reset_bumpless(u0, ref_deg, meas_deg)

    def target(self, ref_deg: float, d: float) -> np.ndarray:
        """u_s: the held command that puts the estimated heading on ``ref_deg`` (min-max)."""
        v = float(np.clip(ref_deg - d, -self.reach_deg, self.reach_deg))
        return self.a * v

    def _observe(self, meas_deg: float) -> None:
        if not self._started:  # first sample: at rest, the measurement in the disturbance
            self.z = np.zeros(self.n + 1)
            self.z[-1] = meas_deg
            self._started = True
            return
        zp = self.Ao @ self.z
        zp[:self.n] += self.B @ self.u
        innov = meas_deg - (float(self.C[0] @ zp[:self.n]) + zp[-1])
        self.z = zp + self.L[:, 0] * innov

    def step(self, ref_deg: float, meas_deg: float) -> np.ndarray:
        self._observe(float(meas_deg))
        x, d = self.z[:self.n], float(self.z[-1])
        us = self.target(ref_deg, d)
        x0 = x - self._Xs @ us
        t0 = time.perf_counter()
        l, u = self._bounds(us, self.u)
        self._solver.update(q=self._linear_term(x0, us, self.u), l=l, u=u)
        if self._warm is not None:
            self._solver.warm_start(x=self._warm[0], y=self._warm[1])
        res = self._solver.solve(raise_error=False)  # a failed solve is handled below
        self.last_solve_s = time.perf_counter() - t0
        self.last_status = res.info.status
        self.steps += 1
        ok = res.info.status_val in _OK and self.last_solve_s <= self.w.time_budget_s and res.x is not None
        if ok:
            self._warm = self._shifted(res.x, res.y)
            v = res.x[:self.m] + us
            cmd = np.clip(v, -self.limit, self.limit)
            self.saturated = bool(np.any(np.abs(v) >= self.limit * (1.0 - 1e-6)))
            self._fallback_active = False
        else:
            if not self._fallback_active:
                self.fallback.reset_bumpless(self.u, ref_deg, meas_deg)
                # alloc spreads the same steady heading over the wheels differently from the MPC:
                # the difference to the last command is carried and decays (time constant
                # FALLBACK_BLEND_S), so an isolated fallback does not kick single wheels
                self._fb_offset = self.u - self.a * self.fallback.v  # v: alloc's restart (reset_bumpless)
                self._fb_offset[1] = 0.0  # alloc's R2 restarts from it exactly (its lag state)
                self._fallback_active = True
            self._fb_offset *= self._fb_decay
            cmd = np.clip(self.fallback.step(ref_deg, meas_deg) + self._fb_offset, -self.limit, self.limit)
            self.saturated = self.fallback.saturated
            self.fallbacks += 1
        if self._rate:  # exactly (OSQP: to its tolerance), and for the fallback too
            du = self.w.rate_limit * self.dt_s
            cmd = np.clip(cmd, self.u - du, self.u + du)
        self.used_fallback = not ok
        self.u = cmd
        return cmd.copy()

    # ------------------------------------------------------------------------------ analysis
    def unconstrained_gain(self) -> np.ndarray:
        """F with ``u~_0 = -F [x~_0; u~_prev]``: the QP's minimiser without constraints."""
        sol = np.linalg.solve(self.Hc, np.hstack([self.Fx, self.Fu]))
        return sol[:self.m]

    def linear_ss(self):
        """Discrete (A, B, C, D) from the heading error e = r - y [deg] to u of the unconstrained
        MPC with its observer (the loop analysis sets r = 0, so y = -e).

        Controller state [z (a-posteriori x, d), u_prev]; at sample k with y_k:
        ``z_k = (I - L Co)(Ao z_{k-1} + Bo u_{k-1}) + L y_k``, ``u_k = us + F...`` with
        ``u_s = a (r - d)`` (no clip).
        """
        n, m = self.n, self.m
        F = self.unconstrained_gain()
        Fx, Fu = F[:, :n], F[:, n:]
        Co = np.hstack([self.C, np.ones((1, 1))])
        Bo = np.vstack([self.B, np.zeros((1, m))])
        L = self.L
        IL = np.eye(n + 1) - L @ Co
        # u_k = M z_k + Nu u_{k-1} + Nr r, with x~ = x - Xs us, u~_prev = u_prev - us, us = a (r - d)
        # us as a function of z: us = a r - a d
        Ez = np.zeros((1, n + 1))
        Ez[0, n] = 1.0
        Us_z = -np.outer(self.a, Ez)  # d(us)/dz
        Us_r = self.a.reshape(m, 1)
        Xs = self._Xs
        # u = us - Fx (x - Xs us) - Fu (u_prev - us)
        Mz = Us_z - Fx @ (np.hstack([np.eye(n), np.zeros((n, 1))]) - Xs @ Us_z) + Fu @ Us_z
        Mu = -Fu
        Mr = Us_r + Fx @ Xs @ Us_r + Fu @ Us_r
        # z_k = IL Ao z_{k-1} + IL Bo u_{k-1} + L y_k; state xc_k = [z_{k-1}; u_{k-1}], input y_k
        Azz, Azu, Bzy = IL @ self.Ao, IL @ Bo, L
        # u_k = Mz z_k + Mu u_{k-1} + Mr r = Mz Azz z_{k-1} + (Mz Azu + Mu) u_{k-1} + Mz L y_k + Mr r
        Ac = np.block([[Azz, Azu], [Mz @ Azz, Mz @ Azu + Mu]])
        By = np.vstack([Bzy, Mz @ Bzy])
        Cc = np.hstack([Mz @ Azz, Mz @ Azu + Mu])
        Dy = Mz @ Bzy
        # input e = r - y with r = 0: y = -e
        self._Mr = Mr
        return Ac, -By, Cc, -Dy
