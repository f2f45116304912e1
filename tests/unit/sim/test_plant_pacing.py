"""The plant as clock source paces on the wall-clock schedule (mwcv_sim/core/pacing.py): a timer
call that comes late takes every tick due since the last one (at most pace_max_debt_s of sim
time), a call on time one, an early one none; pace_max_debt_s 0 is the former one tick per call.
The node is built in this process on a leased domain and its timer callback called by hand
on a fake wall clock (no executor: nothing else runs)."""
from __future__ import annotations

import pytest

from mwcv_bringup.testing import next_domain_id

RATE = 5.0
TICK_NS = 10_000_000  # publish_rate_hz 100
PERIOD_S = TICK_NS * 1e-9 / RATE


@pytest.fixture()
def plant(monkeypatch):
    import rclpy

    from mwcv_sim import plant_node

    wall = [1000.0]
    monkeypatch.setattr(plant_node.time, "monotonic", lambda: wall[0])
    made = []

    def make(**params):
        args = ["x", "--ros-args", "-p", "publish_clock:=true", "-p", f"realtime_factor:={RATE}",
                "-p", "lockstep:=false", *[a for k, v in params.items() for a in ("-p", f"{k}:={v}")]]
        if made:  # a second node in the same test: its own parameters
            rclpy.shutdown()
        rclpy.init(args=args, domain_id=next_domain_id())
        node = plant_node.PlantNode()
        made.append(node)
        return node, wall

    yield make
    made[-1].destroy_node()
    rclpy.shutdown()


def test_a_late_call_takes_every_tick_due(plant):
    node, wall = plant(pace_max_burst=1000)
    t0 = wall[0]
    wall[0] = t0 + 0.5 * PERIOD_S
    node._pace()
    assert node.sim_ns == 0  # early: nothing due yet
    wall[0] = t0 + PERIOD_S
    node._pace()
    assert node.sim_ns == TICK_NS  # on time: one tick
    wall[0] = t0 + 5 * PERIOD_S  # three periods missed
    node._pace()
    assert node.sim_ns == 5 * TICK_NS
    wall[0] = t0 + 1000 * PERIOD_S  # a 4 s stall: 0.1 s of sim time caught up, the rest dropped
    node._pace()
    assert node.sim_ns == 15 * TICK_NS
    assert node.pacer.dropped == 985
    wall[0] += PERIOD_S
    node._pace()
    assert node.sim_ns == 16 * TICK_NS  # on the restarted schedule


def test_the_catch_up_is_spread_over_the_calls(plant):
    """pace_max_burst 2 (the default), no controller: a call takes at most 2 ticks; the debt is
    made up a tick per call."""
    node, wall = plant()
    t0 = wall[0]
    wall[0] = t0 + PERIOD_S
    node._pace()
    wall[0] = t0 + 5 * PERIOD_S  # three periods missed: 4 due
    sims = []
    for k in range(5):
        node._pace()
        sims.append(node.sim_ns // TICK_NS)
        wall[0] += PERIOD_S
    assert sims == [3, 5, 7, 8, 9]  # 2, 2, 2 (caught up), then one a period


def test_no_debt_is_one_tick_per_call(plant):
    node, wall = plant(pace_max_debt_s=0.0)
    wall[0] += 5 * PERIOD_S
    node._pace()
    assert node.sim_ns == TICK_NS


def test_after_a_lockstep_wait_ran_out_no_burst(plant):
    """Locked to a controller that stops: the steps within the lockstep's bound are taken at once
    (catch-up), the next one waits; when the wait runs out (lockstep_max_wait_s of wall time) the
    plant takes that step and goes on at the asked rate, without a burst of the time it waited."""
    from mwcv_msgs.msg import WheelCommands

    # one timer call a period: the catch-up within the lockstep's bound (the catch-up bound of two
    # calls a period: test_behind_schedule_a_tick_waits_for_the_inputs_to_keep_up)
    node, wall = plant(lockstep="true", lockstep_max_wait_s=0.5, pace_timer_calls_per_tick=1)
    t0 = wall[0]
    cmd = WheelCommands(status=WheelCommands.STATUS_OK)  # stamped 0: the controller at sim 0
    node._on_cmd(cmd)
    wall[0] = t0 + 9 * PERIOD_S
    for _ in range(10):  # catching up while the controller is at most 3 ticks behind, then one a call
        node._pace()
    bound = 0.05e9 + 2 * TICK_NS  # lockstep_max_lag_s + (clock_every 3 - 1) ticks at 5x
    assert node.sim_ns == bound  # 7 ticks caught up, the 8th waits for the controller
    lock = node.locks["/wheel_cmd"]
    assert lock.waiting
    wall[0] += 0.6  # the controller stays silent longer than the wall bound
    node._pace()
    assert lock.timeouts == 1 and lock.state == "free"
    assert node.sim_ns == bound + TICK_NS  # that step only
    node._pace()
    assert node.sim_ns == bound + TICK_NS  # the wait's time is not made up in a burst
    wall[0] += PERIOD_S
    node._pace()
    assert node.sim_ns == bound + 2 * TICK_NS  # the asked rate from there


def _cmd(status, stamp_ns=0):
    from mwcv_msgs.msg import WheelCommands

    m = WheelCommands(status=status)
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return m


def test_a_controller_that_spoke_gets_one_tick_per_timer_call(plant):
    """Once the controller has spoken, neither its fresh commands nor a late timer call take more
    than the timer's one tick (the mission's pacing is the former one; the decision in
    plant_node._lockstep_allows)."""
    from mwcv_msgs.msg import WheelCommands

    node, wall = plant(lockstep="true")
    wall[0] += 7 * PERIOD_S  # 7 due
    node._on_cmd(_cmd(WheelCommands.STATUS_OK, 0))
    assert node.sim_ns == 0
    for _ in range(3):
        node._pace()
        node._on_cmd(_cmd(WheelCommands.STATUS_OK, node.sim_ns))
    assert node.sim_ns == 3 * TICK_NS


@pytest.mark.parametrize("calls", [1, 2, 3])
def test_the_clock_timer_is_called_pace_timer_calls_per_tick_times_a_period(plant, calls):
    node, _wall = plant(pace_timer_calls_per_tick=calls)
    periods = sorted(t.timer_period_ns for t in node.timers)
    assert any(abs(p - PERIOD_S * 1e9 / calls) <= 1 for p in periods), periods  # (ns, truncated)


@pytest.mark.parametrize("rate, calls", [(5.0, 2), (2.5, 2), (2.0, 1), (1.0, 1)])
def test_the_default_calls_the_clock_timer_twice_a_period_above_2x(plant, rate, calls):
    """pace_timer_calls_per_tick 0 (the default): 2 above 2x real time, 1 at 2x and below (a 5-10 ms
    period is rarely missed: the 1x and 2x graphs as before, without the empty calls)."""
    node, _wall = plant(realtime_factor=rate)
    period_ns = TICK_NS / rate / calls
    assert node.pace_calls == calls
    assert any(abs(t.timer_period_ns - period_ns) <= 1 for t in node.timers), [t.timer_period_ns for t in node.timers]


def test_behind_schedule_a_tick_waits_for_the_inputs_to_keep_up(plant):
    """Two calls a period (the default at 5x), the controller spoken: a tick that makes up time lost
    against the schedule (more than the current period's tick due) is taken only while the
    newest fresh command is within the catch-up bound (pace_catch_up_max_lead_s 0.03 s + the
    /clock granularity, 2 ticks at 5x: 50 ms), not the lockstep's 70 ms, when it comes less than
    a period after the last tick (faster than asked); on schedule, or a period after the last
    tick, the lockstep's bound holds as before. One tick per call throughout."""
    from mwcv_msgs.msg import WheelCommands

    node, wall = plant(lockstep="true")
    assert node.pace_calls == 2
    lock = node.locks["/wheel_cmd"]
    assert (lock.bound_ns, lock.catch_up_ns) == (70_000_000, 50_000_000)
    t0 = wall[0]
    node._on_cmd(_cmd(WheelCommands.STATUS_OK, 0))  # the controller at sim 0
    wall[0] = t0 + 9 * PERIOD_S  # 9 ticks due: behind the schedule
    sims = []
    for _ in range(8):
        node._pace()
        sims.append(node.sim_ns // TICK_NS)
    assert sims == [1, 2, 3, 4, 5, 5, 5, 5]  # one a call, up to 50 ms ahead of the command; then not
    assert not lock.waiting and lock.waits == 0  # (a catch-up not taken is no lockstep wait)
    node._on_cmd(_cmd(WheelCommands.STATUS_OK, 30_000_000))  # the controller keeps up: the plant goes on
    node._pace()
    assert node.sim_ns == 6 * TICK_NS
    for _ in range(6):
        node._pace()
        sims.append(node.sim_ns // TICK_NS)
    # 50 ms ahead of the newest command again (8), then the 9th and last tick due is the current
    # period's (on schedule): the lockstep's bound, 60 ms ahead of it, allowed; then nothing due
    assert sims[-6:] == [7, 8, 9, 9, 9, 9] and node.pacer.debt == 0
    steps = []
    for k in range(10, 14):
        wall[0] = t0 + k * PERIOD_S  # on schedule, one tick due a period, the controller silent at 30 ms
        node._pace()
        steps.append(node.sim_ns // TICK_NS)
    assert steps == [10, 10, 10, 10]  # up to 70 ms ahead of it, then the wait
    # behind the schedule again, the controller 50 ms behind: a tick less than a period after the
    # last one (faster than asked) waits for it; one a period after the last goes under the
    # lockstep's bound (never slower than one call a period)
    node._on_cmd(_cmd(WheelCommands.STATUS_OK, 60_000_000))
    assert node.sim_ns == 11 * TICK_NS  # (the wait ended: 50 ms ahead of the command)
    assert lock.waits == 1  # the lockstep's wait at 70 ms, not the catch-ups
    wall[0] = t0 + 16 * PERIOD_S  # 5 more due
    node._pace()
    assert node.sim_ns == 12 * TICK_NS  # 3 periods after the last tick: the lockstep's bound (60 ms)
    node._pace()
    assert node.sim_ns == 12 * TICK_NS  # at once after it (faster than asked), 70 ms ahead: refused
    wall[0] += PERIOD_S
    node._pace()
    assert node.sim_ns == 13 * TICK_NS  # a period after the last tick: within the lockstep's 70 ms
    assert sum(lock.lead_counts) == 13  # every step taken counted by its lead (the loop delay)


@pytest.mark.parametrize("hold, after", [(False, 6), (True, 5)])
def test_pace_catch_up_hold_bounds_every_tick_behind_the_schedule(plant, hold, after):
    """pace_catch_up_hold: the catch-up bound also for a tick a period after the last one while
    behind the schedule (the plant never leads a lagging graph by more than it); off (the
    default), that tick has the lockstep's bound."""
    from mwcv_msgs.msg import WheelCommands

    node, wall = plant(lockstep="true", pace_catch_up_hold=str(hold).lower())
    t0 = wall[0]
    node._on_cmd(_cmd(WheelCommands.STATUS_OK, 0))
    wall[0] = t0 + 20 * PERIOD_S  # far behind the schedule
    for _ in range(8):
        node._pace()
    assert node.sim_ns == 5 * TICK_NS  # the catch-up bound, 50 ms ahead of the command
    wall[0] += PERIOD_S  # a period after the last tick, still behind
    node._pace()
    assert node.sim_ns == after * TICK_NS


def test_a_waiting_step_is_asked_once_a_period_with_two_calls(plant):
    """With two timer calls a period, a step waiting for a lockstep input is asked again at every
    second call (once a period, as with one call), a step not waiting at every call."""
    from mwcv_msgs.msg import WheelCommands

    node, wall = plant(lockstep="true")
    asked = []
    node._pace = lambda: asked.append(node._timer_calls)
    node._pace_timer(), node._pace_timer()
    assert asked == [1, 2]  # nothing waiting: every call
    node._on_cmd(_cmd(WheelCommands.STATUS_OK, 0))
    node.locks["/wheel_cmd"]._wait_since = wall[0]  # a step waiting for the controller
    asked.clear()
    for _ in range(4):
        node._pace_timer()
    assert asked == [4, 6]


def test_with_the_odometry_lock_the_wheel_commands_keep_the_lockstep_bound(plant):
    """The mission (lockstep_odometry_topic): the fusion's output gets the catch-up bound (0.03 s,
    its stamps are the plant's ticks), the wheel commands the lockstep's (their stamps are the
    controller's lagging clock: a tighter bound waited for a command that could not come)."""
    node, _wall = plant(lockstep="true", lockstep_odometry_topic="/test/odometry")
    odom, wheel = node.locks["/test/odometry"], node.locks["/wheel_cmd"]
    assert (odom.bound_ns, odom.catch_up_ns) == (70_000_000, 30_000_000)
    assert wheel.catch_up_ns == wheel.bound_ns == 70_000_000
