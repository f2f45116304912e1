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
from mwcv_planner.testing import generated_scenario


def generated_problem(seed: int):
    """A scenario nobody tuned the planner to (:func:`mwcv_planner.testing.generated_scenario`)."""
    p = problem_from_dict(generated_scenario(seed))
    check_feasible(p)
    return p


# seed 4 (3 obstacles) has a class 1.19x worse than the optimum and seed 6 (2 obstacles) one 1.8x worse, that
# the cheapest-looking guess lands in; one_obstacle_28kmh: 3.8 % (measured when choosing the
# global stage's score, see solve_global)
@pytest.mark.parametrize("name", ["one_obstacle_28kmh", "gen:4", "gen:6"])
def test_global_stage_within_1pc_of_many_start_reference_and_collision_free(name):
    p = generated_problem(int(name[4:])) if name.startswith("gen:") else load_scenario(name)
    fast = plan(p, "direct")  # raises on a collision or a missed goal
    ref, tried = direct.solve_multistart(p, N=120, max_obstacles=4)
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
    nlp = direct.get_nlp(direct.NlpKey.of(a, 40))
    other = a.with_obstacles([(20, 1, 2, 2.0)])  # another exponent c: another structure
    with pytest.raises(ValueError, match="structure"):
        nlp.parameters(other, 30.0)


def test_warm_started_replan_equals_a_cold_solve():
    p = load_scenario("two_obstacles_28kmh")
    first = plan(p, "direct")
    shift = 3.0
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
