"""The default mission (`make run`, `mwcv up`) as one graph of real processes, asserted from its
topics: goal reached around the obstacle, heading tracked, fused pose close to the truth,
tightly coupled mode while only three satellites are visible, nothing non-finite.

The bounds come from the mission's set-up (src/mwcv_bringup/config/mission.yaml), not from
earlier runs:

* goal: the follower stops within ``goal_tolerance_m`` (1 m) of the goal *in the estimated
  frame*; the truth is off by the estimation error, bounded below by ESTIMATION_MAX_M.
* estimation: differential-grade pseudoranges (0.3 m correlated + 0.5 m white at zenith, ~8
  satellites, HDOP ~1) give a sub-metre fix; 3 m is about 3 sigma of the worst epoch and a
  dead-reckoning filter (no tight mode) drifts past it in the 15 s without a fix at 1.5 m/s
  (see docs/tight.md: several metres after 15 s on this IMU model).
* tracking: the pure-pursuit reference changes by at most ~20 deg over several seconds; the
  controllers (alloc, 0.7 s rise time) follow within a few degrees. 5 deg RMS fails an open
  loop (reference reaches +-20 deg), a wrong sign (diverges) or a controller on stale input.
* command smoothness (issue 16), the figures of ``summary.json`` (``mwcv_bringup.report.command_steps``):
  while the reference is smooth and the fusion's ``/odometry/local`` arrives on time (no stamp
  gap > 25 ms in the last 0.3 s, and no gap > 50 ms of the controller's own commands: a stalled
  controller process did not get its input, although the bag's copy shows it on time; such
  gaps are counted in ``command_gaps_input_on_time``), no control step changes a command by more
  than 0.5 units and the 99.9th percentile of the per-step change is at most 0.2 units. Restricted to an on-time input
  because at 1x on a loaded 2-core machine the fusion falls to 36-62 % of its outputs (gaps up to
  0.4 s, beyond the controller's stale timeout; docs/controllers.md); what the controller answers
  for is that GNSS corrections and late samples never step the commands. How much of a run is on
  time depends on the load, so the evidence is waited for (``_smoothness_evidence``: 300 such
  steps and 10 GNSS fixes followed by them; the vehicle holds the goal heading through further
  corrections meanwhile) instead of a fixed count (``> 100`` failed in fresh-clone runs at load
  8-20). A controller closing its loop on ``/odometry/filtered`` (the pose that steps at every
  fix) fails it; so does the previous version (the plan re-converted about the odom origin,
  reference and heading at different instants: 2 jumps and p99.9 0.38 on a 0.5x run at load 6).
  Over every step the bounds hold at 0.5x, not at 1x under load (docs/controllers.md), so
  asserting them here would assert the fusion's CPU share on the test machine.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from mwcv_msgs.msg import LocalizationStatus

from mwcv_bringup.launch.report import command_steps, ref_in_map
from mwcv_msgs_py.conv import quaternion_to_yaw

pytestmark = [pytest.mark.integration, pytest.mark.slow]

GOAL = (70.0, 8.0)
OBSTACLE = (30.0, 1.0, 2.0)  # x, y, sigma: mission.yaml's planner obstacle
GOAL_TOLERANCE_M = 1.0
ESTIMATION_MAX_M = 3.0
ESTIMATION_RMS_M = 1.5
TRACKING_RMS_DEG = 5.0
SATS_DROP_S, SATS_BACK_S = 25.0, 40.0  # plant gnss_schedule_times_s
# smoothness evidence (_smoothness_evidence): 300 steps make the p99.9 the 99.7th percentile at
# worst (not the maximum of 100, which the jump count already asserts); 5 fixes, each followed by
# at least 5 on-time steps in the window in which a GNSS correction reaches the commands (the
# follower's reference moves 0.15-0.25 s after a fix, docs/controllers.md). At load 11-14 (a run
# with 4 % of its 0.55 s windows free of a 25 ms gap) the drive gave 294 steps and 5 such fixes,
# 60 s at the goal 703 and 10
EVIDENCE_STEPS, EVIDENCE_FIXES, FIX_WINDOW_S = 300, 5, (0.1, 0.4)
EVIDENCE_WAIT_S = 90.0  # sim s at the goal at most


def _smoothness_evidence(g) -> tuple[str | None, dict]:
    """(what is missing or None, the ``command_steps`` figures) from the run's records so far.

    Evidence for the smoothness checks: EVIDENCE_STEPS control steps while the reference is smooth
    and ``/odometry/local`` on time, and EVIDENCE_FIXES GNSS fixes followed by at least 5 such steps
    in FIX_WINDOW_S (where a controller that steps its commands at a GNSS update shows it).
    How much of a run is on time depends on the machine's load (fresh-clone runs at load 8-20
    had fewer than 100 such steps in the drive), so the test waits at the goal until it is there.
    """
    cmd = np.array([(_t(c), c.r1, c.r2, c.l1, c.l2, c.status) for c in g.messages("/wheel_cmd")]).reshape(-1, 6)
    cmd = cmd[np.argsort(cmd[:, 0], kind="stable")]
    refs = [(_t(r), r.heading_rad, r.header.frame_id) for r in g.messages("/heading_ref")]
    map_yaw = {}
    for arr in g.messages("/tf"):
        for tr in arr.transforms:
            if tr.header.frame_id == "map":
                map_yaw.setdefault(tr.child_frame_id, []).append((_t(tr), quaternion_to_yaw(tr.transform.rotation)))
    ref_map = ref_in_map(refs, map_yaw)
    odom_t = np.array([_t(m) for m in g.messages("/odometry/local")])
    sm = command_steps(cmd, ref_map, input_stamps=odom_t)
    n_steps = sm.get("command_steps_input_on_time", 0)
    fixes = 0
    for tf in sorted({_t(f) for f in g.messages("/gps/fix")}):
        w = cmd[(cmd[:, 0] >= tf + FIX_WINDOW_S[0]) & (cmd[:, 0] <= tf + FIX_WINDOW_S[1])]
        if len(w) > 1 and command_steps(w, ref_map, input_stamps=odom_t).get("command_steps_input_on_time", 0) >= 5:
            fixes += 1
    sm["fixes_with_on_time_steps"] = fixes
    if n_steps < EVIDENCE_STEPS or fixes < EVIDENCE_FIXES:
        return (f"{n_steps} on-time steps (need {EVIDENCE_STEPS}), {fixes} GNSS fixes followed by on-time "
                f"steps (need {EVIDENCE_FIXES})"), sm
    return None, sm


def _segment_distance(a, b, p) -> float:
    """Distance from point p to the segment a-b."""
    a, b, p = (np.asarray(v, float) for v in (a, b, p))
    s = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
    return float(np.hypot(*(a + s * (b - a) - p)))


def _t(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _finite(*values) -> bool:
    return all(math.isfinite(v) for v in values)


@pytest.mark.timeout(600)  # its waits: ready 90 s + goal 240 s + 3 s + evidence 90 s (x 2 wall) + the shutdown
def test_default_mission_reaches_the_goal_on_the_fused_pose(mwcv_graph):
    g = mwcv_graph("mission", rate=1.0, ready_timeout=90.0)
    for topic in ("/ground_truth/odom", "/odometry/filtered", "/odometry/local", "/localization/status",
                  "/heading_ref", "/wheel_cmd", "/cmd_vel", "/tf", "/plan", "/gps/fix"):
        g.topic(topic)
    g.wait_for("/planner/status", lambda s: s.message == "goal reached", timeout=240.0,
                        since_now=False, description="the planner reporting the goal reached")
    g.sleep(3.0)  # the vehicle brakes to a stop
    g.check_required()
    # at the goal the controller holds the goal heading through further GNSS corrections: wait
    # there until the run holds enough on-time evidence for the smoothness checks (see below)
    t_wait_end = g.now() + EVIDENCE_WAIT_S
    while (ev := _smoothness_evidence(g))[0] is not None and g.now() < t_wait_end:
        g.sleep(2.0)
    g.check_required()

    truth = np.array([(_t(m), m.pose.pose.position.x, m.pose.pose.position.y,
                       quaternion_to_yaw(m.pose.pose.orientation), m.twist.twist.linear.x)
                      for m in g.messages("/ground_truth/odom")])
    est_msgs = g.messages("/odometry/filtered")
    est = np.array([(_t(m), m.pose.pose.position.x, m.pose.pose.position.y,
                     quaternion_to_yaw(m.pose.pose.orientation)) for m in est_msgs])

    # nothing non-finite on any output
    assert all(_finite(m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.orientation.z,
                       m.twist.twist.linear.x) for m in est_msgs)
    cmds = g.messages("/wheel_cmd")
    assert cmds and all(_finite(c.r1, c.r2, c.l1, c.l2) for c in cmds)
    assert max(max(abs(c.r1), abs(c.r2), abs(c.l1), abs(c.l2)) for c in cmds) <= 3.0 + 1e-9
    refs = g.messages("/heading_ref")
    assert refs and all(_finite(r.heading_rad) for r in refs)
    assert all(_finite(v.twist.linear.x) and v.twist.linear.x >= 0.0 for v in g.messages("/cmd_vel"))

    # the vehicle stood still until there was a plan, then drove to the goal and stopped there.
    # When there was a plan: the stamp of the first /plan the probe holds (latched, stamped when
    # the planner published it; the follower's first heading_ref comes after it). Not the first
    # heading_ref the probe holds: the probe's latched reader gets only the newest ref at its
    # match, which on a loaded machine came seconds after the drive began (suite11 run C: the
    # truth at 1.5 m/s before it). The mission plans once (no obstacle changes on a topic), so
    # the /plan the probe holds is the first one.
    t_plan0 = min(_t(g.messages("/plan")[0]), _t(refs[0]))
    assert np.all(np.abs(truth[truth[:, 0] < t_plan0 - 0.5, 4]) < 1e-9)
    dist_goal = math.hypot(truth[-1, 1] - GOAL[0], truth[-1, 2] - GOAL[1])
    assert dist_goal <= GOAL_TOLERANCE_M + ESTIMATION_MAX_M, (dist_goal, truth[-1])
    assert abs(truth[-1, 4]) < 0.05, f"still moving at {truth[-1, 4]:.2f} m/s after the goal"
    # around the obstacle (the truth, not the estimate). The plan, made in the estimated frame,
    # keeps well outside the field's 2 sigma (f_R = exp(-d^2 / (2 sigma^2)) < 0.14; ~3 sigma,
    # 5.96 m); the vehicle drives the plan in the estimated frame, so the truth may pass closer
    # by the estimation error, bounded by ESTIMATION_MAX_M: that is the bound. A straight line
    # from the start to the goal (2.41 m, 1.2 sigma) fails it, the old 1-sigma disc did not.
    plan = g.messages("/plan")[-1]
    plan_xy = np.array([(p.pose.position.x, p.pose.position.y) for p in plan.poses])
    plan_clearance = np.min(np.hypot(plan_xy[:, 0] - OBSTACLE[0], plan_xy[:, 1] - OBSTACLE[1]))
    assert plan_clearance > 2.0 * OBSTACLE[2], f"the plan passes {plan_clearance:.2f} m from the obstacle"
    bound = plan_clearance - ESTIMATION_MAX_M
    assert _segment_distance(truth[0, 1:3], GOAL, OBSTACLE[:2]) < bound  # the bound tells the two apart
    clearance = np.min(np.hypot(truth[:, 1] - OBSTACLE[0], truth[:, 2] - OBSTACLE[1]))
    assert clearance > bound, (f"passed {clearance:.2f} m from the obstacle centre (< the plan's "
                               f"{plan_clearance:.2f} m less {ESTIMATION_MAX_M:g} m)")
    assert truth[:, 1].max() > GOAL[0] - GOAL_TOLERANCE_M - ESTIMATION_MAX_M

    # fused position against the truth, over the whole run after initialisation
    xt = np.interp(est[:, 0], truth[:, 0], truth[:, 1])
    yt = np.interp(est[:, 0], truth[:, 0], truth[:, 2])
    err = np.hypot(est[:, 1] - xt, est[:, 2] - yt)
    assert err.max() < ESTIMATION_MAX_M, f"max horizontal error {err.max():.2f} m"
    assert math.sqrt(np.mean(err ** 2)) < ESTIMATION_RMS_M
    window = (est[:, 0] > SATS_DROP_S) & (est[:, 0] < SATS_BACK_S)
    assert window.any() and err[window].max() < ESTIMATION_MAX_M

    # heading tracking while following: truth heading against the zero-order-held reference
    # (the follower publishes it in odom, REP-105: turned into map with map -> odom from /tf)
    map_yaw = {}
    for arr in g.messages("/tf"):
        for tr in arr.transforms:
            if tr.header.frame_id == "map":
                map_yaw.setdefault(tr.child_frame_id, []).append((_t(tr), quaternion_to_yaw(tr.transform.rotation)))
    ref_map = ref_in_map([(_t(r), r.heading_rad, r.header.frame_id) for r in refs], map_yaw)
    assert len(ref_map) > 0.9 * len(refs)
    rt = ref_map[:, 0]
    rv = np.unwrap(ref_map[:, 1])
    t_done = max(_t(v) for v in g.messages("/cmd_vel") if v.twist.linear.x > 0.0)  # the follower's last speed
    follow = (truth[:, 0] > rt[0] + 2.0) & (truth[:, 0] < t_done)
    idx = np.searchsorted(rt, truth[follow, 0], side="right") - 1
    e = np.rad2deg((rv[idx] - truth[follow, 3] + np.pi) % (2 * np.pi) - np.pi)
    assert follow.sum() > 100 and math.sqrt(np.mean(e ** 2)) < TRACKING_RMS_DEG, math.sqrt(np.mean(e ** 2))

    # commands smooth through GNSS updates while the heading input is on time (module docstring),
    # over the drive and the hold at the goal, once the evidence is there
    missing, sm = _smoothness_evidence(g)
    assert missing is None, f"not enough on-time evidence after {EVIDENCE_WAIT_S:g} s at the goal: {missing}"
    assert sm["command_jumps_input_on_time"] == 0, sm
    assert sm["command_step_p999_input_on_time"] <= 0.2, sm

    # modes: loosely coupled with 8 satellites, tightly coupled with 3, loosely coupled again
    st = [(_t(s), s.mode, s.satellites_visible) for s in g.messages("/localization/status")]
    during = [m for t, m, _ in st if SATS_DROP_S + 3.0 < t < SATS_BACK_S]
    before = [m for t, m, _ in st if 5.0 < t < SATS_DROP_S]
    after = [m for t, m, _ in st if t > SATS_BACK_S + 10.0]
    assert before and set(before) == {LocalizationStatus.MODE_LOOSE}, before
    assert during and set(during) == {LocalizationStatus.MODE_TIGHT}, during
    assert after and after[-1] == LocalizationStatus.MODE_LOOSE, after
    assert all(n == 3 for t, _, n in st if SATS_DROP_S + 1.5 < t < SATS_BACK_S - 0.5)
