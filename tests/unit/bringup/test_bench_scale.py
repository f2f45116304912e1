"""Issue 9: the executor switch, the scale benchmarks' graph building and the vectorised hot paths."""
import math
import os

import numpy as np
import pytest


def test_executor_kind_default_env_and_rejection(monkeypatch):
    from mwcv_msgs_py import node_util as U

    monkeypatch.delenv(U.EXECUTOR_ENV, raising=False)
    assert U.executor_kind() == U.DEFAULT_EXECUTOR == "events"
    monkeypatch.setenv(U.EXECUTOR_ENV, "single")
    assert U.executor_kind() == "single"
    assert U.executor_kind("multi") == "multi"  # an explicit argument wins
    monkeypatch.setenv(U.EXECUTOR_ENV, "bogus")
    with pytest.raises(ValueError, match="MWCV_EXECUTOR"):
        U.executor_kind()


def test_vehicles_graph_one_clock_unique_names_namespaces():
    from mwcv_bringup.bench.scale import vehicles_graph

    g = vehicles_graph(3)
    assert len(g.nodes) == 3 * len({n.node for n in g.nodes})
    assert len({n.name for n in g.nodes}) == len(g.nodes)  # the orchestrator keys by name
    assert {n.namespace for n in g.nodes} == {"v1", "v2", "v3"}
    clocks = [n for n in g.nodes if n.clock_source]
    assert len(clocks) == 1 and clocks[0].namespace == "v1" and g.use_sim_time
    for n in g.nodes:
        if n.node == "plant" and n.namespace != "v1":
            assert n.parameters["publish_clock"] is False


def test_proc_cpu_counts_this_process():
    from mwcv_bringup.bench.executor import proc_cpu_s

    import resource

    def rusage_s() -> float:  # the kernel's other account of the same CPU time: getrusage(2)
        r = resource.getrusage(resource.RUSAGE_SELF)
        return r.ru_utime + r.ru_stime

    c0, r0 = proc_cpu_s(os.getpid()), rusage_s()
    x = 0
    while rusage_s() - r0 < 0.2:  # burn 0.2 s of CPU (CPU time, not wall time: load does not matter)
        for i in range(10_000):
            x += i * i
    dc, dr = proc_cpu_s(os.getpid()) - c0, rusage_s() - r0
    # /proc/<pid>/stat counts in clock ticks (1/SC_CLK_TCK s): the two agree to two ticks, which
    # a wrong field (children's time: 0), a missing tick conversion (x100) or a constant all fail
    assert dc == pytest.approx(dr, abs=2.0 / os.sysconf("SC_CLK_TCK") + 0.01), (dc, dr)


def _extrapolate_reference(out, imu, w_off, max_horizon_s=0.5):
    """The per-sample recursion the vectorised extrapolate replaced."""
    from mwcv_localization.core.predict import quat_to_dcm
    from mwcv_localization.core.rotation import exp_so3

    C = quat_to_dcm(out.orientation_map_xyzw)
    v_b = np.asarray(out.velocity_body_mps, float)
    pos = np.asarray(out.position_map_m, float).copy()
    t_prev, limit = out.stamp_ns, out.stamp_ns + int(max_horizon_s * 1e9)
    for t, w in imu:
        if t <= t_prev:
            continue
        if t > limit:
            break
        dt = (t - t_prev) * 1e-9
        v0 = C @ v_b
        C = C @ exp_so3((np.asarray(w) - w_off) * dt)
        pos += 0.5 * (v0 + C @ v_b) * dt
        t_prev = t
    return t_prev, pos, C


@pytest.mark.parametrize("n", [1, 2, 3, 10, 60])
def test_vectorised_extrapolate_matches_the_recursion(n):
    from mwcv_localization.core.fusion import FusionOutput
    from mwcv_localization.core.predict import extrapolate, quat_to_dcm
    from mwcv_localization.core.rotation import dcm_to_quat, rpy_to_dcm

    rng = np.random.default_rng(n)
    out = FusionOutput(stamp_ns=10**9, position_map_m=np.array([1.0, 2.0, 0.1]),
                       orientation_map_xyzw=dcm_to_quat(rpy_to_dcm(0.02, -0.01, 0.8)),
                       velocity_map_mps=np.zeros(3), velocity_body_mps=np.array([1.5, 0.02, 0.0]),
                       angular_velocity_body_radps=np.zeros(3), pose_covariance=np.zeros((6, 6)),
                       twist_covariance=np.zeros((6, 6)), lat_deg=0.0, lon_deg=0.0, alt_m=0.0,
                       position_covariance_enu_m2=np.zeros((3, 3)), mode="loose")
    imu = [(10**9 - 10**7, rng.normal(0, 0.1, 3))]  # before the output: ignored
    imu += [(10**9 + k * 10**7, rng.normal(0, 0.1, 3)) for k in range(n + 1)]
    imu.insert(3, (imu[2][0], np.zeros(3)))  # a repeated stamp: ignored
    w_off = np.array([0.001, -0.002, 0.003])
    p = extrapolate(out, imu, w_off)
    t, pos, C = _extrapolate_reference(out, imu, w_off)
    assert p.stamp_ns == t
    np.testing.assert_allclose(p.position_map_m, pos, atol=1e-12)
    np.testing.assert_allclose(quat_to_dcm(p.orientation_map_xyzw), C, atol=1e-12)


def test_exp_so3_batch_equals_scalar_including_tiny_angles():
    from mwcv_localization.core.predict import _exp_so3_batch
    from mwcv_localization.core.rotation import exp_so3

    th = np.array([[0.0, 0.0, 0.0], [1e-10, -2e-10, 0.0], [0.1, -0.2, 0.3], [0.0, 0.0, math.pi / 2]])
    R = _exp_so3_batch(th)
    for k in range(len(th)):
        np.testing.assert_allclose(R[k], exp_so3(th[k]), atol=1e-15)
    np.testing.assert_allclose(exp_so3([0.0, 0.0, math.pi / 2]) @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)


def test_plant_clip_nonfinite_to_zero_and_saturation_flag():
    from mwcv_msgs_py.plant_model import HeadingPlant

    p = HeadingPlant(dt_s=0.005, actuator_limit=3.0)
    u, sat = p.clip([0.5, -4.0, np.nan, np.inf])
    np.testing.assert_array_equal(u, [0.5, -3.0, 0.0, 0.0])
    assert sat and isinstance(u, np.ndarray)
    u, sat = p.clip(np.array([1.0, 2.0, -3.0, 0.0]))
    assert not sat


def test_lockstep_figures_of_the_window_are_the_counters_increase_inside_it():
    from types import SimpleNamespace as NS

    from mwcv_bringup.bench.scale import _sim_values

    def report(t, waits, waited):
        vals = [NS(key="lockstep /odometry/local waits", value=str(waits)),
                NS(key="lockstep /odometry/local waited_s", value=str(waited)),
                NS(key="lockstep /odometry/local state", value="locked"), NS(key="realtime_factor", value="4.9")]
        return t, NS(status=[NS(name="fusion: filter", values=[NS(key="lockstep x waits", value="99")]),
                             NS(name="plant: simulation", values=vals)])

    msgs = [report(t, 10 * t, 0.5 * t) for t in range(0, 30, 5)]  # sim 0, 5, ... 25
    v = _sim_values(msgs, 4.0, 21.0)  # the reports at 5 .. 20 s are inside
    assert v["lockstep_window_sim_s"] == 15.0
    assert v["lockstep /odometry/local waits"] == 150.0
    assert v["lockstep /odometry/local waited_s"] == pytest.approx(7.5)
    assert "lockstep /odometry/local state" not in v
    assert _sim_values(msgs[:1], 0.0, 100.0) == {}  # one report: no increase to give
