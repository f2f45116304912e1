"""Direct method: the optimal control problem of thesis eq. 3-13/3-19/3-23 transcribed by
direct collocation (Legendre, degree 3, piecewise-constant u) and solved by IPOPT through
CasADi's ``nlpsol``.

It is the cross-check and the warm start of the indirect PMP solver (:mod:`.pmp`): the
multipliers of the continuity constraints approximate the costates (:func:`costates_from_duals`).
"""
from __future__ import annotations

import functools
import hashlib
import math
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from .errors import PlanningError
from .guesses import Guess, candidate_guesses
from .model import (CA, MIN_BORDER_SLOTS, MIN_OBSTACLE_SLOTS, SymProblem, dynamics,
                    problem_parameters, running_cost)
from .scenario import Problem

#: Typical magnitudes of [V r psi x y delta] used to scale the NLP variables.
STATE_SCALE = np.array([0.5, 0.2, 1.0, 50.0, 50.0, 0.2])
U_SCALE = 0.05  # [rad/s]


@dataclass
class DirectSolution:
    """Result of one IPOPT solve.

    ``t_s`` (N+1,), ``X`` (6, N+1), ``u`` (N,) piecewise constant on [t_k, t_k+1),
    ``lam`` (6, N+1) costate estimate, ``J`` the NLP objective (RK4 quadrature of L).
    """

    t_s: np.ndarray
    X: np.ndarray
    u: np.ndarray
    lam: np.ndarray
    J: float
    T_s: float
    iterations: int
    solve_time_s: float
    label: str = ""
    stats: dict = field(default_factory=dict)


def _collocation_coefficients(d: int = 3):
    """Legendre collocation: C (derivative), D (continuity), B (quadrature) coefficients."""
    tau = np.append(0.0, ca.collocation_points(d, "legendre"))
    C = np.zeros((d + 1, d + 1))
    D = np.zeros(d + 1)
    B = np.zeros(d + 1)
    for j in range(d + 1):
        basis = np.poly1d([1.0])
        for r in range(d + 1):
            if r != j:
                basis *= np.poly1d([1.0, -tau[r]]) / (tau[j] - tau[r])
        D[j] = basis(1.0)
        dp = np.polyder(basis)
        for r in range(d + 1):
            C[j, r] = dp(tau[r])
        B[j] = np.polyint(basis)(1.0)
    return tau, C, D, B


def _interval_function(key: "NlpKey") -> ca.Function:
    """CasADi function of one collocation interval (scaled variables).

    (Xk_s, Xc_s (6 x d), u_s, h, P) -> (collocation residuals / S (6 x d), X_end / S, integral
    of L), P the problem parameters of :class:`~.model.SymProblem`.
    """
    d = key.d
    _tau, C, D, B = _collocation_coefficients(d)
    S = ca.DM(STATE_SCALE)
    Xk_s = ca.SX.sym("Xk", 6)
    Xc_s = ca.SX.sym("Xc", 6, d)
    u_s = ca.SX.sym("u")
    h = ca.SX.sym("h")
    P = ca.SX.sym("P", SymProblem.size(key.slots, key.border_slots))
    p = SymProblem(key.slots, key.border_slots, P)
    u = U_SCALE * u_s
    pts = [S * Xk_s] + [S * Xc_s[:, j] for j in range(d)]
    res, q = [], 0
    for j in range(1, d + 1):
        xp = sum(C[r, j] * pts[r] for r in range(d + 1))
        xs = [pts[j][i] for i in range(6)]
        f = ca.vertcat(*dynamics(p, xs, u, CA))
        res.append((h * f - xp) / S)
        q = q + B[j] * h * running_cost(p, xs, u, CA)
    Xend = sum(D[r] * pts[r] for r in range(d + 1))
    return ca.Function("interval", [Xk_s, Xc_s, u_s, h, P], [ca.horzcat(*res), Xend / S, q])


def costates_from_duals(nu: np.ndarray, X: np.ndarray, u: np.ndarray, p: Problem,
                        dt_s: float) -> np.ndarray:
    """Costates lambda(t_k) from the multipliers nu_k of the continuity ``X_k+1 - X_end,k = 0``.

    With CasADi's Lagrangian ``J + nu' g`` the discrete stationarity conditions are a
    discretisation of the costate equation (eq. 3-21) with ``lambda(t_k+1) = -nu_k``
    (checked against the PMP solution in the tests).
    lambda(t_0) is one explicit Euler step of eq. 3-21 backwards from lambda(t_1).
    """
    from .pmp import costate_rhs  # local import: pmp imports this module

    lam = np.zeros((6, X.shape[1]))
    lam[:, 1:] = -nu
    lam0dot = costate_rhs(p, X[:, :1], lam[:, 1:2])
    lam[:, 0] = lam[:, 1] - dt_s * lam0dot[:, 0]
    return lam




@dataclass(frozen=True)
class NlpKey:
    """The structure of a parametric NLP: what a problem cannot change without a rebuild.

    Intervals N, collocation degree d, obstacle and border slots (a problem may use fewer:
    the others get weight 0), IPOPT's iteration limit and tolerance, and the backend
    (``expand``: an SX NLP built in memory, see :class:`ParametricNlp`). Everything else is a
    parameter or a bound of the NLP: the vehicle and the speed (the coefficients of eq. 3-11),
    start, goal, final time (free or fixed: a bound on T), the weights Q, R, W, W_A, sigma_A,
    the obstacles and borders with their exponents c. So one NLP per (N, slots) serves every
    scenario, shipped or unseen (issue 18).
    """

    N: int
    d: int = 3
    slots: int = MIN_OBSTACLE_SLOTS
    border_slots: int = MIN_BORDER_SLOTS
    max_iter: int = 500
    tol: float = 1e-8
    expand: bool = False

    @staticmethod
    def of(p: Problem, N: int, d: int = 3, min_slots: int = MIN_OBSTACLE_SLOTS,
           max_iter: int = 500, tol: float = 1e-8, expand: bool = False) -> "NlpKey":
        return NlpKey(N=int(N), d=int(d), slots=max(min_slots, len(p.obstacles)),
                      border_slots=max(MIN_BORDER_SLOTS, len(p.borders)),
                      max_iter=int(max_iter), tol=float(tol), expand=bool(expand))

    def structure(self) -> tuple:
        """What the NLP's functions depend on (the compiled library's key): not the IPOPT
        options, not the backend."""
        return (self.N, self.d, self.slots, self.border_slots)


def compile_mode() -> str:
    """How :class:`ParametricNlp` gets a compiled NLP (``MWCV_PLANNER_COMPILE``):

    * ``background`` (default): a structure not yet in :func:`cache_dir` is solved by the MX
      backend this time while a detached, niced process compiles it for the next commands
      (so no command, test or node start waits for gcc; every later one loads in ~10 ms);
    * ``sync``: compile before the first solve (what `make` or a benchmark warm-up wants);
    * ``0``: never (the MX backend, as before issue 18).
    """
    mode = os.environ.get("MWCV_PLANNER_COMPILE", "background")
    if mode not in ("background", "sync", "0"):
        raise ValueError(f"MWCV_PLANNER_COMPILE = {mode!r} must be background, sync or 0")
    return mode


def cache_dir() -> Path:
    """Where compiled NLPs are kept: ``$MWCV_CACHE_DIR``, else ``$XDG_CACHE_HOME/mwcv``, else
    ``~/.cache/mwcv`` (subfolder ``planner``)."""
    root = os.environ.get("MWCV_CACHE_DIR")
    if not root:
        root = os.path.join(os.environ.get("XDG_CACHE_HOME") or
                            os.path.join(os.path.expanduser("~"), ".cache"), "mwcv")
    return Path(root) / "planner"


def _formulation_hash(key: NlpKey) -> str:
    """Hash of everything a compiled NLP depends on: its structure, the CasADi version, the
    scaling, the compiler flags and the source of the formulation (this module and
    :mod:`.model`), so an edit of either compiles anew instead of loading a stale library."""
    from . import model

    h = hashlib.sha256(repr((key.structure(), ca.__version__, STATE_SCALE.tolist(),
                             U_SCALE, _cflags())).encode())
    for path in (model.__file__, __file__):
        h.update(Path(path).read_bytes())
    return h.hexdigest()[:16]


#: The functions IPOPT calls (CasADi's names): compiled into one library per structure.
NLP_FUNCTIONS = ("nlp", "nlp_grad", "nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l")
#: gcc flags of the compiled NLP. Measured (N = 120, 4 MB of C): -O0 3.6 s of CPU to compile,
#: a 5-iteration solve 0.13-0.19 s of CPU; -O1 9-10 s to compile once, 0.12 s to solve
#: (IPOPT's own work is then ~0.08-0.1 s of it, so a higher level could gain little).
CFLAGS = ("-O1", "-fPIC", "-shared")


def _cflags() -> tuple:
    """:data:`CFLAGS`, the optimisation level replaced by ``$MWCV_PLANNER_OPT`` when set (e.g.
    ``-O0``: a third of the compile time for a ~1.3x slower solve; the tests use it)."""
    opt = os.environ.get("MWCV_PLANNER_OPT")
    return ((opt,) + CFLAGS[1:]) if opt else CFLAGS


class ParametricNlp:
    """Direct collocation NLP of one problem structure (:class:`NlpKey`), built once and
    solved for any problem that fits it.

    Legendre collocation of degree 3 on N intervals with piecewise-constant u (an A-stable
    scheme: the lateral/yaw modes, up to -24 1/s at 2 m/s, would need RK4 steps < 0.1 s in a
    shooting method). Decision variables (scaled by :data:`STATE_SCALE`, :data:`U_SCALE`):
    the states at the N + 1 nodes and at the 3 N collocation points, the N controls and
    T / T_n (T_n a parameter: the final-time scale; a fixed final time is the bound T / T_n =
    1). Constraints: the collocation equations, continuity at the nodes, and the boundary
    conditions of eq. 3-23 (as bounds: they change per solve without a rebuild). Objective:
    the collocation quadrature of L (eq. 3-19). Parameters: :class:`~.model.SymProblem`, plus
    T_n. CasADi SX graph of one interval called through ``map`` from an MX NLP (CasADi
    differentiates one interval, not N), ``nlpsol("ipopt")``, exact Hessian.

    Backends (``backend`` attribute), measured on the 2-core machine (CPU time of a
    5-iteration solve of the two-obstacle scenario at N = 120):

    * ``compiled`` (default): the MX NLP's functions (:data:`NLP_FUNCTIONS`) C-code-generated
      by CasADi and compiled by gcc (:data:`CFLAGS`) once per structure into
      :func:`cache_dir`, keyed by :func:`_formulation_hash`; later builds (other processes,
      other scenarios of the structure) load the library in ~10 ms. Solve 0.12 s. Compiling
      costs the code generation (~1 s) and gcc (10-30 s of CPU at N = 120, a few at 30), once
      per machine and structure, by default in a background process (:func:`compile_mode`)
      while this process uses the MX backend; compiles take a file lock (one per structure).
    * ``mx`` (no compiler, or ``MWCV_PLANNER_COMPILE=0``): build 0.2-0.5 s, solve 0.3-0.4 s
      (0.22 s of it in CasADi's MX virtual machine).
    * ``expand`` (``key.expand``): the SX NLP in memory: build 2.7 s (CasADi's symbolic
      Hessian of 3000 variables), solve 0.12 s. Serialising it instead (``Function.save``)
      was measured: 69 MB, 2 s to load: not used.

    Build one through :func:`get_nlp` (an LRU cache of the structures seen).
    """

    def __init__(self, key: NlpKey):
        self.key = key
        N, d = key.N, key.d
        self.N, self.d, self.free = N, d, True
        self.tau = _collocation_coefficients(d)[0]
        self.nP = SymProblem.size(key.slots, key.border_slots)
        self.nX, self.nC = 6 * (N + 1), 6 * d * N
        self.nw = self.nX + self.nC + N + 1
        t0 = time.perf_counter()
        base = {"print_level": 0, "sb": "yes", "max_iter": key.max_iter, "tol": key.tol}
        self.options = {"print_time": False, "error_on_fail": False,
                        "ipopt": dict(base, mu_strategy="adaptive")}
        self.backend, self.note, self.library = "mx", "", None
        mode = "0" if key.expand else compile_mode()
        if mode != "0":
            try:
                lib = self.library_path()
                if not lib.exists():
                    if mode == "sync":
                        self.compile()
                    else:
                        self.note = "compiling in the background"
                        _spawn_compile(key)
                if lib.exists():
                    self.solver = ca.nlpsol("ocp", "ipopt", str(lib), self.options)
                    self.backend, self.library, self.note = "compiled", lib, ""
            except (OSError, RuntimeError, subprocess.SubprocessError) as exc:
                self.note = f"not compiled ({type(exc).__name__}: {exc}); MX backend"
        if self.backend != "compiled":
            self.solver = self._build(expand=key.expand)
            self.backend = "expand" if key.expand else "mx"
        self.build_time_s = time.perf_counter() - t0

    def _build(self, expand: bool) -> ca.Function:
        key, N, d = self.key, self.N, self.d
        G = _interval_function(key).map("intervals", "serial", N, [3, 4], [])
        Xs = ca.MX.sym("Xs", 6, N + 1)
        Xc = ca.MX.sym("Xc", 6, d * N)
        Us = ca.MX.sym("Us", 1, N)
        P = ca.MX.sym("P", self.nP + 1)
        Ts = ca.MX.sym("Ts")
        T = P[self.nP] * Ts
        res, Xend, q = G(Xs[:, :N], Xc, Us, T / N, P[:self.nP])
        cont = Xs[:, 1:] - Xend
        w = ca.vertcat(ca.vec(Xs), ca.vec(Xc), ca.vec(Us), Ts)
        g = ca.vertcat(ca.vec(cont), ca.vec(res))
        assert int(w.shape[0]) == self.nw
        return ca.nlpsol("ocp", "ipopt", {"f": ca.sum2(q), "x": w, "g": g, "p": P},
                         dict(self.options, expand=expand))

    def library_path(self) -> Path:
        """The compiled library of this structure in :func:`cache_dir` (it may not exist)."""
        k = self.key
        return cache_dir() / (f"nlp-N{k.N}-d{k.d}-o{k.slots}-b{k.border_slots}-"
                              f"{_formulation_hash(k)}.so")

    def compile(self) -> Path:
        """Generate and compile this structure's library into the cache unless it is there
        (atomically, under a file lock: concurrent processes compile once). Returns its path."""
        import fcntl

        import shutil

        lib = self.library_path()
        lib.parent.mkdir(parents=True, exist_ok=True)
        if lib.exists():
            return lib
        if shutil.which(_cc()) is None:
            raise OSError(f"no C compiler {_cc()!r} on the PATH")
        with open(lib.with_name(lib.name + ".lock"), "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if lib.exists():  # another process compiled it while this one waited
                return lib
            solver = self._build(expand=False)
            with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
                cg = ca.CodeGenerator("nlp.c", {"with_header": False})
                cg.add(solver.oracle())
                for name in NLP_FUNCTIONS[1:]:
                    cg.add(solver.get_function(name))
                cg.generate(tmp + os.sep)
                out = Path(tmp) / lib.name
                subprocess.run([_cc(), *_cflags(), str(Path(tmp) / "nlp.c"),
                                "-o", str(out), "-lm"], check=True, capture_output=True,
                               timeout=1800)
                os.replace(out, lib)
        return lib

    def parameters(self, p: Problem, Tn: float) -> np.ndarray:
        """The parameter vector of problem ``p`` (ValueError when it does not fit the slots)."""
        return np.append(problem_parameters(p, self.key.slots, self.key.border_slots), Tn)


def compile_structure(N: int, d: int, slots: int, border_slots: int) -> Path:
    """Compile one structure's NLP into the cache (the background process's entry)."""
    key = NlpKey(N=N, d=d, slots=slots, border_slots=border_slots)
    nlp = ParametricNlp.__new__(ParametricNlp)
    nlp.key, nlp.N, nlp.d = key, N, d
    nlp.nP = SymProblem.size(slots, border_slots)
    nlp.nX, nlp.nC = 6 * (N + 1), 6 * d * N
    nlp.nw = nlp.nX + nlp.nC + N + 1
    nlp.options = {"print_time": False, "error_on_fail": False, "ipopt": {"print_level": 0}}
    return nlp.compile()


_SPAWNED: set = set()


def _cc() -> str:
    return os.environ.get("CC", "gcc")


def _spawn_compile(key: NlpKey) -> None:
    """Start a detached, niced process that compiles ``key``'s structure (unless one holds
    its lock already: a compile under way)."""
    import fcntl

    import shutil

    if key.structure() in _SPAWNED or shutil.which(_cc()) is None:  # (no compiler: MX only)
        return
    _SPAWNED.add(key.structure())
    probe = ParametricNlp.__new__(ParametricNlp)
    probe.key = key
    lib = probe.library_path()
    lib.parent.mkdir(parents=True, exist_ok=True)
    with open(lib.with_name(lib.name + ".lock"), "w") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return  # being compiled
        fcntl.flock(lock, fcntl.LOCK_UN)
    src = str(Path(__file__).resolve().parents[2])  # the folder holding mwcv_planner
    env = dict(os.environ, MWCV_PLANNER_COMPILE="sync",
               PYTHONPATH=os.pathsep.join([src] + [v for v in [os.environ.get("PYTHONPATH")] if v]))
    code = ("import os; os.nice(10); from mwcv_planner.core.direct import compile_structure; "
            f"compile_structure({key.N}, {key.d}, {key.slots}, {key.border_slots})")
    subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.DEVNULL,
                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                     start_new_session=True, env=env)


@functools.lru_cache(maxsize=8)
def get_nlp(key: NlpKey) -> ParametricNlp:
    """The parametric NLP of a structure, built (or loaded compiled) on first use and kept (8
    structures: a command needs the full and the coarse grid, a node the same)."""
    return ParametricNlp(key)


class Transcription:
    """The parametric NLP of :class:`ParametricNlp` bound to one problem: bounds and
    parameters of ``p``; the NLP comes from the cache (:func:`get_nlp`), so building a
    Transcription of a problem whose structure was seen costs nothing.

    Parameters
    ----------
    p : Problem
    N : int
        Intervals.
    d : int
        Collocation degree.
    T_guess : float
        Final-time scale for a free final time [s] (the variable is T / T_guess).
    expand : bool
        CasADi ``expand`` (an SX NLP): ~10x the build time for a ~2.5x faster solve (see
        :class:`ParametricNlp`): what a node that replans wants, not a one-shot CLI.
    """

    def __init__(self, p: Problem, N: int, d: int = 3, T_guess: float | None = None,
                 max_iter: int = 500, tol: float = 1e-8, expand: bool = False):
        self.p, self.N, self.d = p, N, d
        self.nlp = get_nlp(NlpKey.of(p, N, d, max_iter=max_iter, tol=tol, expand=expand))
        self.solver, self.tau = self.nlp.solver, self.nlp.tau
        self.nX, self.nC = self.nlp.nX, self.nlp.nC
        dist = math.hypot(*(p.Xf[3:5] - p.X0[3:5]))
        self.free = p.tf is None
        self.Tn = float(T_guess if T_guess is not None else (p.tf or 1.5 * dist / p.U))
        if not self.free:
            self.Tn = float(p.tf)
        self.P = self.nlp.parameters(p, self.Tn)
        lbx = -np.inf * np.ones(self.nlp.nw)
        ubx = np.inf * np.ones(self.nlp.nw)
        # boundary conditions (eq. 3-23) as bounds on the first and last node
        lbx[:6] = ubx[:6] = p.X0 / STATE_SCALE
        lbx[self.nX - 6:self.nX] = ubx[self.nX - 6:self.nX] = p.Xf / STATE_SCALE
        if self.free:
            # the path length U T cannot be shorter than the straight start-goal distance
            lbx[-1] = max(0.999 * dist / p.U, 1e-3) / self.Tn
            ubx[-1] = 20.0 * max(dist / p.U, 1.0) / self.Tn
        else:  # a fixed final time: T / T_n = 1 (the NLP's T variable fixed by its bounds)
            lbx[-1] = ubx[-1] = 1.0
        self.lbx, self.ubx = lbx, ubx

    def initial_point(self, guess: Guess) -> np.ndarray:
        """The scaled NLP variables of a guess (collocation points interpolated)."""
        if guess.u.size != self.N:
            raise ValueError(f"guess has {guess.u.size} intervals, the transcription {self.N}")
        tk = guess.t_s
        tc = (tk[:-1, None] + self.tau[None, 1:] * np.diff(tk)[:, None]).ravel()
        Xc0 = np.vstack([np.interp(tc, tk, guess.X[i]) for i in range(6)])
        w0 = np.concatenate([(guess.X / STATE_SCALE[:, None]).ravel(order="F"),
                             (Xc0 / STATE_SCALE[:, None]).ravel(order="F"),
                             guess.u / U_SCALE, [guess.T_s / self.Tn]])
        return np.clip(w0, self.lbx, self.ubx)

    def solve(self, guess: Guess) -> DirectSolution:
        """Solve from one guess (N intervals).

        A replan's warm start is its guess (:func:`shifted_guess`). Decision (measured):
        IPOPT's warm-start mode with the previous multipliers shifted the same way, or zero,
        took the same 4-5 iterations as this cold mode from the shifted guess (a replan moves
        the start by 0.3 m and an obstacle by 1 m), so it is not used.

        Raises
        ------
        PlanningError
            ``not_converged`` when IPOPT does not report success.
        """
        p, N = self.p, self.N
        solver = self.solver
        w0 = self.initial_point(guess)
        t0 = time.perf_counter()
        r = solver(x0=w0, p=self.P, lbx=self.lbx, ubx=self.ubx, lbg=0.0, ubg=0.0)
        elapsed = time.perf_counter() - t0
        stats = solver.stats()
        if not stats.get("success", False):
            raise PlanningError("not_converged", f"IPOPT did not converge from guess "
                                f"'{guess.label}': {stats.get('return_status')}")
        w = np.asarray(r["x"]).ravel()
        Xv = w[:self.nX].reshape(N + 1, 6).T * STATE_SCALE[:, None]
        off = self.nX + self.nC
        uv = w[off:off + N] * U_SCALE
        Tv = float(w[-1] * self.Tn)
        # multipliers of the scaled continuity Xs_k+1 - Xend_k / S = 0 -> of X_k+1 - Xend_k = 0
        nu = np.asarray(r["lam_g"]).ravel()[:6 * N].reshape(N, 6).T / STATE_SCALE[:, None]
        lam = costates_from_duals(nu, Xv, uv, p, Tv / N)
        return DirectSolution(t_s=np.linspace(0.0, Tv, N + 1), X=Xv, u=uv, lam=lam,
                              J=float(r["f"]), T_s=Tv, iterations=int(stats["iter_count"]),
                              solve_time_s=elapsed, label=guess.label,
                              stats={"return_status": stats.get("return_status")})


def solve_direct(p: Problem, guess: Guess, d: int = 3) -> DirectSolution:
    """Solve the OCP by direct collocation from one initial guess (see :class:`Transcription`)."""
    return Transcription(p, len(guess.u), d, T_guess=guess.T_s).solve(guess)


def guess_cost(p: Problem, g: Guess) -> float:
    """Cost of eq. 3-19 (+ attractor) along a guess's own states and controls (trapezoid rule,
    no integration of the dynamics): the cheap score of its homotopy class, see
    :func:`solve_global`."""
    from .model import running_cost

    return float(np.trapezoid(running_cost(p, g.X, np.append(g.u, g.u[-1])), g.t_s))


#: The global stage's coarse grid: intervals = max(COARSE_MIN, N // COARSE_FACTOR), and its
#: IPOPT tolerance (a score needs J to ~1e-4, not 1e-8).
COARSE_FACTOR, COARSE_MIN, COARSE_TOL = 4, 20, 1e-5
#: Classes whose coarse J is within this fraction of the best one are all solved on the full
#: grid (the coarse grid's discretisation error could reorder classes closer than that:
#: measured, the coarse J is 0.2-0.3 % above the full one, by nearly the same amount for
#: every class of a problem).
CLASS_MARGIN = 0.005
#: Distinct classes (local optima of the coarse grid) solved on the full grid, best coarse J
#: first: the coarse grid can misjudge a class that threads between close obstacles
#: (measured: one at 87.0 coarse, 68.8 full, next to one at 83.6 coarse, 81.5 full).
CLASSES = 2


def resampled_guess(sol: DirectSolution, N: int, label: str) -> Guess:
    """A solution on another grid of N intervals (states interpolated at the new nodes, the
    zoh control sampled at the interval midpoints)."""
    t = np.linspace(0.0, sol.T_s, N + 1)
    X = np.vstack([np.interp(t, sol.t_s, sol.X[i]) for i in range(6)])
    tm = 0.5 * (t[1:] + t[:-1])
    u = sol.u[np.clip(np.searchsorted(sol.t_s, tm, side="right") - 1, 0, sol.u.size - 1)]
    return Guess(t_s=t, X=X, u=u, T_s=sol.T_s, label=label)


def solve_global(p: Problem, N: int = 120, d: int = 3, max_obstacles: int = 4,
                 extra_guesses: list[Guess] | None = None, expand: bool = False,
                 classes: int | None = None, coarse_N: int | None = None
                 ) -> tuple[DirectSolution, list[dict]]:
    """A cheap global stage that picks the homotopy class, then one full NLP solve of it.

    The obstacle field has local optima, one per side of each obstacle near the path (a
    gradient method converges to the one of its guess). The classes are enumerated by
    :func:`~.guesses.candidate_guesses` (each base curve times the 2^n combinations of sides of
    the n <= ``max_obstacles`` obstacles near it: at most 2 x 16 guesses); each is solved on a
    coarse grid (N / 4 intervals, tolerance 1e-5: about a tenth of a full solve), and only the
    class with the lowest coarse J (and any within :data:`CLASS_MARGIN` of it) is solved on the
    full grid, starting from its coarse solution.

    Decision (measured, docs/planner.md): the cost of a guess's own path
    (:func:`guess_cost`, microseconds) was tried first as the score: it ranks the classes of
    the shipped two-obstacle scenario wrongly (its "left" guess is 8 % cheaper, the optimum is
    on the right by 1 %), and on generated scenarios its best class was 18 % worse than the
    optimum in 1 of 5, so the score is the coarse solve. The blind multi-start
    (:func:`solve_multistart`, a full solve per guess) remains the tests' reference.

    Returns (best, tried) as :func:`solve_multistart`; ``tried`` lists every guess with its
    coarse J (``J_coarse``) and, for the ones solved on the full grid, J and status.
    """
    guesses = candidate_guesses(p, N, max_obstacles) + list(extra_guesses or [])
    classes = CLASSES if classes is None else classes
    Nc = coarse_N or max(COARSE_MIN, N // COARSE_FACTOR)
    T_guess = float(np.median([g.T_s for g in guesses]))
    coarse = Transcription(p, Nc, d, T_guess=T_guess, tol=COARSE_TOL, expand=expand)
    tried, scored = [], []
    for g in guesses:
        row = {"guess": g.label}
        tried.append(row)
        try:
            sc = coarse.solve(resampled_guess(g, Nc, g.label) if Nc != N else g)
        except PlanningError as exc:
            row.update(J_coarse=None, status=f"coarse: {exc}")
            continue
        row.update(J_coarse=sc.J, status="coarse ok", iterations_coarse=sc.iterations)
        scored.append((sc.J, len(scored), sc, row))
    scored.sort(key=lambda t: (t[0], t[1]))
    fine = Transcription(p, N, d, T_guess=T_guess, expand=expand)
    best, seen = None, []
    for Jc, _i, sc, row in scored:
        if len(seen) >= classes and Jc > (1.0 + CLASS_MARGIN) * scored[0][0]:
            break
        if any(abs(Jc - J0) <= 1e-6 * abs(J0) and np.allclose(sc.X[3:5], X0, atol=1e-2)
               for J0, X0 in seen):
            row["status"] = "coarse ok, same optimum as a solved guess"
            continue
        seen.append((Jc, sc.X[3:5]))
        try:
            sol = fine.solve(resampled_guess(sc, N, row["guess"]))
        except PlanningError as exc:  # the next class by coarse J
            row["status"] = str(exc)
            continue
        row.update(J=sol.J, status="ok", iterations=sol.iterations, T_s=sol.T_s)
        if best is None or sol.J < best.J:
            best = sol
    if best is None:
        raise PlanningError("not_converged", f"IPOPT converged from none of the {len(guesses)} "
                            f"initial guesses: {[t['status'] for t in tried]}")
    return best, tried


def prepare(p: Problem, N: int = 120, d: int = 3, expand: bool = False) -> float:
    """Build (into the cache) the NLPs :func:`solve_global` and a replan of a problem of
    ``p``'s structure use: the full grid and the coarse one. Returns the build time [s]."""
    t0 = time.perf_counter()
    get_nlp(NlpKey.of(p, N, d, expand=expand))
    get_nlp(NlpKey.of(p, max(COARSE_MIN, N // COARSE_FACTOR), d, tol=COARSE_TOL, expand=expand))
    return time.perf_counter() - t0


def shifted_guess(p: Problem, t_s: np.ndarray, X: np.ndarray, u: np.ndarray, shift_s: float,
                  N: int) -> Guess:
    """A replan's initial guess: the previous plan (t_s (K,), X (6, K), u zoh (K - 1,) or
    (K,)) from ``shift_s`` on, resampled on N intervals over the remaining time, and corrected
    to start at ``p.X0`` (the offset of the new start to the old path at ``shift_s`` fades out
    linearly to the goal, which stays). The final time of a free-tf problem starts at the
    remaining time."""
    t_s = np.asarray(t_s, float)
    X = np.asarray(X, float)
    u = np.asarray(u, float)[:t_s.size - 1]
    shift = float(np.clip(shift_s, 0.0, 0.9 * t_s[-1]))
    T = float(t_s[-1] - shift) if p.tf is None else float(p.tf)
    t = np.linspace(0.0, T, N + 1)
    tq = shift + t * (t_s[-1] - shift) / T
    Xg = np.vstack([np.interp(tq, t_s, X[i]) for i in range(6)])
    fade = 1.0 - t / T
    Xg += (p.X0 - Xg[:, 0])[:, None] * fade[None, :]
    Xg += (p.Xf - Xg[:, -1])[:, None] * (1.0 - fade)[None, :]
    tm = 0.5 * (tq[1:] + tq[:-1])
    ug = u[np.clip(np.searchsorted(t_s, tm, side="right") - 1, 0, u.size - 1)]
    return Guess(t_s=t, X=Xg, u=ug, T_s=T, label=f"shifted previous plan (+{shift:.2f} s)")


def solve_multistart(p: Problem, N: int = 120, d: int = 3, max_obstacles: int = 3,
                     extra_guesses: list[Guess] | None = None) -> tuple[DirectSolution, list[dict]]:
    """Solve from every candidate guess (:func:`~.guesses.candidate_guesses`), keep the cheapest.

    The blind multi-start (the old default, now the reference of the tests and benchmarks
    against which :func:`solve_global` is checked).

    Returns
    -------
    best : DirectSolution
    tried : list of dict
        One entry per guess: label, J (or None) and status, for the diagnostics.

    Raises
    ------
    PlanningError
        ``not_converged`` when no guess converges.
    """
    guesses = candidate_guesses(p, N, max_obstacles) + list(extra_guesses or [])
    tr = Transcription(p, N, d, T_guess=float(np.median([g.T_s for g in guesses])))
    best, tried = None, []
    for g in guesses:
        try:
            s = tr.solve(g)
        except PlanningError as exc:
            tried.append({"guess": g.label, "J": None, "status": str(exc)})
            continue
        tried.append({"guess": g.label, "J": s.J, "status": "ok", "iterations": s.iterations,
                      "T_s": s.T_s})
        if best is None or s.J < best.J:
            best = s
    if best is None:
        raise PlanningError("not_converged", f"IPOPT converged from none of the {len(guesses)} "
                            f"initial guesses: {[t['status'] for t in tried]}")
    return best, tried
