"""The fast direct planner (issue 18 aim 1): the parametric NLP cached per structure, the
global stage that picks the homotopy class, warm-started replans and the compiled replay.

References are independent computations: the blind many-start solve (a full solve from every
candidate guess), a freshly built NLP, a cold solve, the Python replay loop."""

import numpy as np
import pytest

from mwcv_planner.core import direct
from mwcv_planner.core.evaluate import evaluate, evaluate_python
from mwcv_planner.core.planner import plan
from mwcv_planner.core.scenario import check_feasible, load_scenario, problem_from_dict
from mwcv_planner.testing import generated_scenario, shipped_multistart, shipped_plan


def generated_problem(seed: int):
    """A scenario nobody tuned the planner to (:func:`mwcv_planner.testing.generated_scenario`)."""
    p = problem_from_dict(generated_scenario(seed))
    check_feasible(p)
    return p


# seed 4 (3 obstacles) has a class 1.19x worse than the optimum and seed 6 (2 obstacles) one 1.8x worse, that
# the cheapest-looking guess lands in; one_obstacle_28kmh: 3.8 % (measured when choosing the
# global stage's score, see solve_global)
# one_obstacle_28kmh reads test_planner_methods' direct plan and many-start reference from the
# process-level cache (shipped_plan, shipped_multistart): in that module's xdist group (its
# module fixtures' users, tests/conftest.py), so that one worker computes them once
_WITH_METHODS = pytest.mark.xdist_group("tests/unit/planner/test_planner_methods.py")


@pytest.mark.parametrize("name", [pytest.param("one_obstacle_28kmh", marks=_WITH_METHODS), "gen:4", "gen:6"])
def test_global_stage_within_1pc_of_many_start_reference_and_collision_free(name):
    if name.startswith("gen:"):
        p = generated_problem(int(name[4:]))
        fast = plan(p, "direct")  # raises on a collision or a missed goal
        ref, tried = direct.solve_multistart(p, N=120, max_obstacles=4)
    else:  # the same calls as test_planner_methods': computed once per process
        p = load_scenario(name)
        fast, (ref, tried) = shipped_plan(name, "direct"), shipped_multistart(name, N=120, max_obstacles=4)
    J_ref = evaluate(p, ref.t_s, np.append(ref.u, ref.u[-1]), "zoh").J
    assert fast.J <= 1.01 * J_ref, (fast.J, J_ref, fast.diagnostics["best_guess"], tried)
    full = [t for t in fast.diagnostics["guesses"] if "J" in t]
    # the point of the stage: fewer full solves than guesses
    assert len(full) < len(tried), fast.diagnostics["guesses"]
    for d, (_x, _y, s, _c) in zip(fast.min_obstacle_distance_m, p.obstacles):
        assert d >= s


def test_cached_nlp_gives_the_same_answer_as_a_fresh_build():
    a = load_scenario("two_obstacles_9kmh")
    # the obstacle sits on b's obstacle-free path (which passes (30.4, 6.1)): a solve that
    # ignored b's obstacles would pass through it
    b = a.with_speed(6.3).with_obstacles([(30.0, 6.0, 2.5, 1.0)]).with_goal(60.0, 30.0, 0.5)
    key = direct.NlpKey.of(b, 60)
    assert key == direct.NlpKey.of(a, 60)  # same structure: the NLP is reused
    g = direct.candidate_guesses(b, 60)[0]
    direct.Transcription(a, 60).solve(direct.candidate_guesses(a, 60)[0])  # the cache holds a's
    hits = direct.get_nlp.cache_info().hits
    cached = direct.Transcription(b, 60, T_guess=g.T_s)
    assert direct.get_nlp.cache_info().hits == hits + 1 and cached.nlp is direct.get_nlp(key)
    s1 = cached.solve(g)
    fresh = direct.Transcription(b, 60, T_guess=g.T_s)
    fresh.nlp = direct.ParametricNlp(key)  # a new build, not the cache's
    fresh.solver = fresh.nlp.solver
    s2 = fresh.solve(g)
    assert fresh.nlp is not cached.nlp
    assert s1.J == pytest.approx(s2.J, rel=1e-10)
    np.testing.assert_allclose(s1.X, s2.X, atol=1e-8)
    # and the parameters really are b's: the replay on b's model (its speed, coefficients,
    # goal) reaches b's goal with the NLP's cost, and b's obstacle is cleared
    ev = evaluate(b, s1.t_s, np.append(s1.u, s1.u[-1]), "zoh")
    assert ev.position_error_m < 0.1 and ev.J == pytest.approx(s1.J, rel=0.01)
    assert ev.min_obstacle_distance_m[0] > 2.5


def test_structure_mismatch_is_refused():
    a = load_scenario("two_obstacles_9kmh")
    nlp = direct.get_nlp(direct.NlpKey.of(a, 40))  # 3 obstacle slots
    other = a.with_obstacles([(20, 1, 2, 1.0), (30, 5, 2, 1.0), (40, 9, 2, 1.0), (45, 20, 2, 1.0)])
    with pytest.raises(ValueError, match="structure"):
        nlp.parameters(other, 30.0)
    assert direct.NlpKey.of(other, 40).slots == 4  # its own NLP has a slot more


def _collocation_cost(p, tr, w):
    """The NLP's objective recomputed in numpy from the problem's own numbers (the numpy
    running cost, not the NLP's symbolic parameters): the collocation quadrature of L."""
    from mwcv_planner.core.model import running_cost

    _tau, _C, _D, B = direct._collocation_coefficients(tr.d)
    N, S = tr.N, direct.STATE_SCALE[:, None]
    Xc = w[tr.nX:tr.nX + tr.nC].reshape(N * tr.d, 6).T * S
    u = np.repeat(w[tr.nX + tr.nC:tr.nX + tr.nC + N] * direct.U_SCALE, tr.d)
    h = w[-1] * tr.Tn / N
    L = running_cost(p, Xc, u)
    return float(np.sum(np.tile(B[1:], N) * h * L))


@pytest.mark.parametrize("variant", ["shipped", "weights", "exponents", "fixed_tf", "borders_off"])
def test_one_nlp_serves_every_scenario_with_its_own_numbers(variant):
    """Weights, exponents c, borders and the final time are parameters (or bounds) of one NLP
    per (N, slots): its objective at a point equals the numpy cost of that problem."""
    a = load_scenario("two_obstacles_9kmh")
    p = {"shipped": a,
         "weights": problem_from_dict({**generated_scenario(3), "weights": dict(
             Q_diag=[2.0, 0.5, 0.1, 0, 3e-2, 4.0], R=3.0), "repulsor_weight": 12.0,
             "attractor": dict(weight=2.5, sigma=11.0)}),
         "exponents": a.with_obstacles([(20.0, 1.6, 2.0, 2.5), (50.0, 20.0, 3.0, 1.5)]),
         "fixed_tf": problem_from_dict({**generated_scenario(5), "tf": 31.0}),
         "borders_off": problem_from_dict(generated_scenario(8))}[variant]
    N = 40
    tr = direct.Transcription(p, N)
    assert tr.nlp is direct.get_nlp(direct.NlpKey.of(a, N))  # the same NLP for all of them
    g = direct.candidate_guesses(p, N)[0]
    w = tr.initial_point(g)
    f = float(tr.solver.get_function("nlp_f")(w, tr.P))
    assert f == pytest.approx(_collocation_cost(p, tr, w), rel=1e-10)
    s = tr.solve(g)
    if p.tf is not None:
        assert s.T_s == pytest.approx(p.tf, abs=1e-12)
    ev = evaluate(p, s.t_s, np.append(s.u, s.u[-1]), "zoh")
    assert ev.position_error_m < 0.1 and ev.J == pytest.approx(s.J, rel=0.02)


def test_compiled_nlp_equals_the_mx_one_and_is_reused(tmp_path, monkeypatch):
    """The C-compiled NLP (compiled once into the cache, then loaded) solves exactly as the
    MX one, for two scenarios of the structure; another process's load is a cache hit."""
    monkeypatch.setenv("MWCV_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("MWCV_PLANNER_OPT", "-O0")  # the same code, compiled in a third of the time
    p = load_scenario("one_obstacle_28kmh")
    q = problem_from_dict(generated_scenario(6))
    key = direct.NlpKey(N=20, tol=1e-9)
    monkeypatch.setenv("MWCV_PLANNER_COMPILE", "0")
    mx = direct.ParametricNlp(key)
    monkeypatch.setenv("MWCV_PLANNER_COMPILE", "sync")
    compiled = direct.ParametricNlp(key)
    assert (mx.backend, compiled.backend) == ("mx", "compiled"), compiled.note
    assert compiled.library.parent == tmp_path / "planner" and compiled.library.exists()
    again = direct.ParametricNlp(key)  # what a second command does: load, no compile
    assert again.backend == "compiled" and again.library == compiled.library
    assert again.build_time_s < compiled.build_time_s
    for prob in (p, q):
        g = direct.candidate_guesses(prob, 20)[0]
        sols = []
        for nlp in (mx, again):
            tr = direct.Transcription(prob, 20, T_guess=g.T_s, tol=1e-9)
            tr.nlp, tr.solver = nlp, nlp.solver
            sols.append(tr.solve(g))
        assert sols[0].J == pytest.approx(sols[1].J, rel=1e-9)
        np.testing.assert_allclose(sols[0].X, sols[1].X, atol=1e-6)


def test_warm_started_replan_equals_a_cold_solve():
    p = load_scenario("two_obstacles_28kmh")
    first = plan(p, "direct")
    # Replanned 4 s into the first plan (was 3 s, issue 18 suite time): from the 3 s start the
    # cold reference's global stage spends 13 of its 15 s in one coarse guess
    # (hermite+obs1left+obs0left, 220 IPOPT iterations, a guess it then discards); from 4 s the
    # cold plan takes 1.7 s. The check is the same: a warm start shifted by the wrong time
    # (0 s, or 90 % of the plan) lands in the other homotopy class (J 64.48 against 61.85, the
    # paths 10 m apart) and fails it, as it does from 3 s.
    shift = 4.0
    k = int(np.searchsorted(first.t_s, shift))
    x, y, psi = first.X[k, 3], first.X[k, 4], first.X[k, 2]
    q = p.with_start(float(x), float(y), float(psi))
    warm = plan(q, "direct", warm_start=(first, float(first.t_s[k])))
    cold = plan(q, "direct")
    assert warm.diagnostics["warm_start"] and not cold.diagnostics["warm_start"]
    assert warm.J == pytest.approx(cold.J, rel=1e-6)
    assert np.max(np.hypot(*(warm.X[:, 3:5] - cold.X[:, 3:5]).T)) < 0.01
    assert warm.diagnostics["iterations"] < cold.diagnostics["iterations"] + 5


@pytest.mark.parametrize("hold", ["zoh", "linear"])
def test_compiled_replay_equals_the_python_loop(hold):
    p = generated_problem(9)
    rng = np.random.default_rng(5)
    t = np.concatenate([[0.0], np.sort(rng.uniform(0.0, 20.0, 40)), [20.0]])
    u = 0.02 * rng.normal(size=t.size)
    a, b = evaluate(p, t, u, hold), evaluate_python(p, t, u, hold)
    assert a.J == pytest.approx(b.J, rel=1e-12)
    np.testing.assert_allclose(a.X, b.X, rtol=0, atol=1e-10)
    np.testing.assert_allclose(a.min_obstacle_distance_m, b.min_obstacle_distance_m, atol=1e-12)


def test_cached_replay_follows_the_problem_it_is_given():
    """The replay function is kept per problem numbers: a second problem that differs in one
    obstacle, the speed or the start is replayed with its own numbers (the Python loop)."""
    p = generated_problem(9)
    t = np.linspace(0.0, 20.0, 41)
    u = 0.01 * np.sin(t)
    evaluate(p, t, u, "zoh")
    x, y, s, c = p.obstacles[0]
    for q in (p.with_obstacles([(x + 1.0, y, s, c)] + [tuple(o) for o in p.obstacles[1:]]),
              p.with_speed(p.U + 1.0), p.with_start(1.0, -2.0, 0.2), p):
        a, b = evaluate(q, t, u, "zoh"), evaluate_python(q, t, u, "zoh")
        assert a.J == pytest.approx(b.J, rel=1e-12)
        np.testing.assert_allclose(a.X, b.X, rtol=0, atol=1e-10)
