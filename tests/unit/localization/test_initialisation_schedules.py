"""The fusion's start under load (the fault test's flake, issue 18 context).

tests/integration/faults/test_faults.py::test_estimation_error_bounded_through_a_gnss_outage_and_recovering
failed once in 12 fresh-clone runs at load 4-8: from the first second every forward speed,
then every GNSS velocity, then the fixes were rejected and the error grew from 2.4 to 20 m.
Reproduced here in process: the plant's own sensor emulators (mwcv_sim, the graph's
``small_graph(ctrl=False)``: 1.5 m/s straight from t = 0, seed 3) delivered to the core the
way a loaded node receives them (:func:`deliver`). The bad schedule: the ``gps/vel``
subscription matched 2.8 s after the others (or its first message arriving after the
processed time), so the levelling saw a quiet IMU and no GNSS motion ("static": constant
velocity looks like rest to an IMU), and the compass started the filter at rest with a
0.05 m/s sigma while the odometer said 1.5 m/s. On the old core that schedule gives 20 m of
error after 10 s; the random schedules of the hypothesis test fail in about 1 of 4 (checked
on 30c4683's core: 9 of 40 random schedules of the same family above 6.66 m).
"""
from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings, strategies as st

import mwcv_localization
from mwcv_localization import msgconv as M
from mwcv_localization.core.fusion import FusionOutput, LooseFusion
from mwcv_localization.core.ins import BA, BG, N_STATES, POS, VEL, NavState
from mwcv_localization.core.params import load_params
from mwcv_localization.core.rotation import rpy_to_dcm
from mwcv_msgs_py import contract as C
from mwcv_msgs_py.codec import bag_types
from mwcv_msgs_py.plant_model import HeadingPlant
from mwcv_sim.core.sensors import SensorSuite, truth_from_plant
from mwcv_sim.msgs import sensor_messages

NS = 1_000_000_000
SPEED = 1.5  # the fault graph's plant speed_mps
DATUM = "43.9455, -78.8964, 84.0"  # the graph's fusion datum = the plant's map origin
IMU, FIX, GVEL, COMPASS, SPEEDT = (C.IMU.name, C.GPS_FIX.name, C.GPS_VEL.name, C.COMPASS.name,
                                   C.VEHICLE_SPEED.name)
TOPICS = (IMU, FIX, GVEL, COMPASS, SPEEDT)
FUSION_YAML = Path(mwcv_localization.__file__).parent / "params" / "fusion.yaml"


@functools.lru_cache(maxsize=None)
def plant_data(duration_s: float = 14.0, seed: int = 3):
    """(stamp_ns, topic, message) of the plant's sensors in publish order, the truth
    (stamp_ns, x, y) at 100 Hz, and the fix error model: 3 sigma of the largest horizontal fix
    covariance (the integration test's bound)."""
    plant = HeadingPlant(dt_s=0.005, speed_mps=SPEED)
    suite = SensorSuite({"seed": seed}, 200.0)
    msgs, truth = [], []
    prev = plant.speed_mps
    for k in range(1, int(round(duration_s * 200)) + 1):
        plant.step(np.zeros(4))  # no controller: zero wheel commands, straight ahead
        tr = truth_from_plant(plant, k * 0.005, prev)
        prev = plant.speed_mps
        t = k * 5_000_000
        for kind, data in [*suite.step(k, tr), *(("odom", d) for d in suite.step_odometer(k, tr))]:
            msgs += [(t, topic, m) for topic, m in sensor_messages(bag_types, t, kind, data)
                     if topic in TOPICS]
        if k % 2 == 0:
            truth.append((t, plant.pos[0], plant.pos[1]))
    cov = [m.position_covariance for _, tp, m in msgs if tp == FIX]
    bound = 3.0 * max(math.sqrt(c[0] + c[4]) for c in cov)
    return tuple(msgs), np.array(truth, dtype=float), bound


def fusion() -> LooseFusion:
    return LooseFusion(load_params(FUSION_YAML, datum=DATUM))


def deliver(fu, msgs, match: dict, delay: dict, burst: int, late_first: dict,
            imu_stall_s: float = 1.0, timer_s: float = 0.1) -> list:
    """Feed ``msgs`` to ``fu`` as the node receives them under load and drain as it does.

    Arrival (wall = sim time here): nothing stamped before ``match[topic]`` (its subscription
    matched late: lost); the IMU in bursts of ``burst`` samples, each burst when its last
    sample is stamped, plus ``delay[IMU]``; every other message at its stamp plus
    ``delay[topic]``, the first one of a topic in ``late_first`` that much later still (dropped
    as late when the IMU has moved on: the first fix arriving late). Drains as
    ``FusionNode``: after every IMU push (``drain_on_imu``) and by the ``timer_s`` timer, to the
    newest IMU stamp, or the newest of any input when the IMU is silent for ``imu_stall_s``.
    """
    ev = []
    first = set()
    for i, (t, topic, m) in enumerate(msgs):
        ts = t / NS
        if ts < match[topic]:
            continue
        if topic == IMU:
            n = int(round(ts * 100))
            a = (n // burst + 1) * burst / 100.0 + delay[IMU]
        else:
            a = ts + delay[topic]
            if topic in late_first and topic not in first:
                a += late_first[topic]
            first.add(topic)
        ev.append((a, i, t, topic, m))
    ev.sort(key=lambda e: (e[0], e[1]))
    out: list = []
    newest = newest_imu = None
    next_timer = None
    stall = int(imu_stall_s * NS)

    def horizon():
        if newest_imu is None or newest - newest_imu > stall:
            return newest
        return newest_imu

    for a, _, t, topic, m in ev:
        while next_timer is not None and a >= next_timer:  # the timer's drains in between
            out += fu.process_until(horizon())
            next_timer += timer_s
        M.feed(fu, topic, m)
        newest = t if newest is None else max(newest, t)
        if next_timer is None:
            next_timer = a + timer_s
        if topic == IMU:
            newest_imu = t if newest_imu is None else max(newest_imu, t)
            out += fu.process_until(horizon())
    return out + fu.flush()


def horizontal_errors(outs, truth) -> tuple[np.ndarray, np.ndarray]:
    o = [x for x in outs if isinstance(x, FusionOutput)]
    t = np.array([x.stamp_ns for x in o], dtype=float)
    p = np.array([x.position_map_m[:2] for x in o]).reshape(-1, 2)
    x = np.interp(t, truth[:, 0], truth[:, 1])
    y = np.interp(t, truth[:, 0], truth[:, 2])
    return t / NS, np.hypot(p[:, 0] - x, p[:, 1] - y)


# the flake's schedule: gps/vel matched 2.8 s after the other inputs (fusion up at 3.2 s sim)
FLAKE = dict(match={IMU: 3.2, FIX: 3.2, GVEL: 6.0, COMPASS: 3.2, SPEEDT: 3.2},
             delay={k: 0.0 for k in TOPICS}, burst=1, late_first={})

_offset = st.one_of(st.just(0.0), st.floats(0.0, 4.0))


@st.composite
def schedules(draw):
    s0 = draw(st.floats(0.0, 3.0))
    match = {k: s0 + draw(_offset) for k in TOPICS}
    # within the latency window (0.1 s) of the IMU bursts' own delay: what a loaded executor
    # does; beyond it only a topic's first message (then dropped as late: counted)
    d_imu = draw(st.floats(0.0, 0.05))
    delay = {IMU: d_imu, **{k: draw(st.floats(0.0, d_imu + 0.08)) for k in TOPICS if k != IMU}}
    late = draw(st.dictionaries(st.sampled_from([FIX, GVEL, COMPASS, SPEEDT]),
                                st.floats(0.15, 1.5), max_size=3))
    return dict(match=match, delay=delay, burst=draw(st.integers(1, 50)), late_first=late)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sched=schedules())
@example(sched=FLAKE)
def test_the_start_under_any_arrival_schedule_stays_within_the_fix_error_model(sched):
    """Whatever the arrival order, delays and lost first messages, the fused position stays
    within 3 sigma of the fix error model (the integration test's bound) from 1 s after the
    first output on; no speed or GNSS velocity is rejected for long (the start committed to
    nothing its inputs contradict, or a recovery put it right)."""
    msgs, truth, bound = plant_data()
    fu = fusion()
    outs = deliver(fu, msgs, **sched)
    t, e = horizontal_errors(outs, truth)
    assert len(t) > 0, f"never started: {fu.init.describe()}; {fu.counters.summary()}"
    assert t[0] < max(sched["match"].values()) + 7.0, (t[0], fu.counters.summary())
    after = t >= t[0] + 1.0
    assert after.sum() > 20
    k = int(np.argmax(e[after]))
    assert e[after].max() < bound, (f"{e[after][k]:.2f} m at {t[after][k]:.2f} s (started "
                                    f"{t[0]:.2f} s) > {bound:.2f} m; {fu.counters.summary()}")


def test_the_flake_schedule_starts_moving_without_a_rejected_speed():
    """The exact schedule of the flake: the start takes the odometer's 1.5 m/s (it vetoes the
    IMU's "standstill"): no speed rejected at all, no recovery needed."""
    msgs, truth, bound = plant_data()
    fu = fusion()
    outs = deliver(fu, msgs, **FLAKE)
    c = fu.counters
    assert c.odom > 50 and c.odom_rejected == 0 and c.vel_rejected == 0, c.summary()
    assert c.recoveries == 0, c.summary()
    assert not fu.init.state.static  # levelled in motion: the odometer said 1.5 m/s
    t, e = horizontal_errors(outs, truth)
    assert e.max() < bound


def _wrong_start(fu, t_ns: int, truth, yaw_err_deg: float, speed_mps: float):
    """Start the filter on purpose at the truth's position with a confident, wrong state:
    heading off by ``yaw_err_deg``, forward speed ``speed_mps`` along that wrong heading."""
    x, y = np.interp(t_ns, truth[:, 0], truth[:, 1]), np.interp(t_ns, truth[:, 0], truth[:, 2])
    lat, lon, h = (float(v) for v in DATUM.split(","))
    nav = NavState(math.radians(lat), math.radians(lon), h)
    dx = np.zeros(N_STATES)
    dx[POS] = (x, y, 0.0)
    nav.inject(dx)
    yaw = math.radians(yaw_err_deg)  # the vehicle drives east (yaw 0)
    nav.C_bn = rpy_to_dcm(0.0, 0.0, yaw)
    nav.v_enu_mps = np.array([speed_mps * math.cos(yaw), speed_mps * math.sin(yaw), 0.0])
    P0 = np.zeros((N_STATES, N_STATES))
    P0[POS, POS] = np.eye(3) * 1.0
    P0[VEL, VEL] = np.eye(3) * 0.05**2
    P0[6:9, 6:9] = np.eye(3) * math.radians(0.5) ** 2
    P0[BA, BA] = np.eye(3) * 0.02**2
    P0[BG, BG] = np.eye(3) * 1e-3**2
    fu.initialize(t_ns, nav, P0)


@pytest.mark.parametrize("yaw_err_deg, speed_mps", [(0.0, 0.0), (90.0, SPEED)],
                         ids=["at rest while moving", "heading off 90 deg"])
def test_a_filter_started_wrong_is_reinitialised_within_a_few_seconds(yaw_err_deg, speed_mps):
    """Started confidently wrong (the velocity zero at 1.5 m/s, or the heading 90 deg off at
    the right speed: its speeds pass, the GNSS velocities do not), the rejected-velocity rule
    re-initialises from the GNSS track within ``reject_timeout_s`` plus one fix period plus
    1 s, once (counted apart, logged), and the error is then back within the fix error
    model. The fix rules alone (old core) took 10 s or more: the fixes' metre sigma lets a
    lagging estimate through."""
    msgs, truth, bound = plant_data()
    fu = fusion()
    t_start = 2 * NS + 5_000_000  # between fixes, after the first one
    _wrong_start(fu, t_start, truth, yaw_err_deg, speed_mps)
    outs, t_rec = [], None
    for t, topic, m in msgs:
        if t <= t_start:
            continue
        M.feed(fu, topic, m)
        if topic == IMU:
            outs += fu.process_until(t)
            if t_rec is None and fu.counters.recoveries:
                t_rec = t
    outs += fu.flush()
    c = fu.counters
    limit = fu.p.reject_timeout_s + 1.0 + 1.0
    assert t_rec is not None and (t_rec - t_start) / NS <= limit, \
        (None if t_rec is None else (t_rec - t_start) / NS, c.summary())
    assert c.velocity_recoveries == 1 and c.recoveries == 1, c.summary()
    t, e = horizontal_errors(outs, truth)
    after = t > t_rec / NS + 1.0
    assert after.sum() > 100 and e[after].max() < bound, (e[after].max(), bound)
