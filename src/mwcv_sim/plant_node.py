"""ROS node: the simulated ROMWCV heading plant (thin wrapper over mwcv_msgs_py.plant_model).

Subscribes ``wheel_cmd`` (mwcv_msgs/WheelCommands) and, with ``speed_command_enabled``,
``cmd_vel`` (geometry_msgs/TwistStamped: linear.x is the forward-speed setpoint, reached at
``max_accel_mps2``; a command older than ``speed_command_timeout_s`` brakes to a stop, like a
vehicle whose autonomy went silent; without it the speed stays ``speed_mps``), steps the identified model at ``rate_hz``
and publishes ``ground_truth/odom`` (nav_msgs/Odometry: pose in ``map``, twist in the child frame
``truth/base_link``) and, with ``publish_tf`` (off by default), ``map -> truth/base_link`` on ``/tf``: the truth has
its own frame names so nothing collides with the estimate's ``map -> odom -> base_link``
(the plant's ``map`` is the fusion's when the fusion's datum is the plant's, as in the mission).
With ``publish_clock`` it is the graph's clock: it advances simulated time by
one step per tick, ``realtime_factor`` times faster than the wall clock, and publishes ``/clock``.
``/diagnostics``: the real-time factor reached (WARN below 90 % of ``realtime_factor``) and the
command inputs.

The vehicle's sensors are emulated in the same process, from the exact plant state after
every integration step (:class:`mwcv_sim.core.sensors.SensorSuite`): ``imu/data``,
``compass/heading``, ``gnss/raw``, ``gps/fix``, ``gps/vel`` and ``vehicle/speed`` (each switched by
``<sensor>_enabled``; rates must divide ``rate_hz``). Their messages of one tick are published
after that tick's ``/clock``, so no message is stamped ahead of the clock. All noise comes from
``seed``: the same seed and commands give the same sensor data (docs/sim.md).

Decision (issue 18): what the plant publishes every tick (``/clock``, the truth, the sensors) is
built with the codec's rosbags types and published as serialized CDR (``publish(bytes)``), not as
rclpy messages: an rclpy ``Odometry`` costs 96 us to build and 29 us to serialize in the
publisher, rosbags' 8 + 8 us (IMU 54 against 37 us, ``vehicle/speed`` 125 against 40 us; CPU
time, ``timeit`` at load 12), and the plant is the clock source whose CPU paces the graph at
``realtime_factor`` 5. The bytes are the codec's, which ``tests/unit/msgs_py/test_codec.py``
checks against rclpy's for every builder; the first use of each type generates its serializer
(0.11 s for all of them, once per start).

Decision (issue 18, ``clock_max_rate_hz``): faster than real time, ``/clock`` is published at
most ``clock_max_rate_hz`` times per WALL second (default 200): every ``k``-th tick, ``k =
ceil(publish_rate_hz x realtime_factor / clock_max_rate_hz)``, each message advancing the
graph's time by ``k`` ticks (:func:`clock_every`). At 1x and 2x (100 and 200 ticks per wall
second) every tick still publishes it, so nothing changes there; at 5x ``k`` = 3 (167 messages
per wall second, 30 ms of sim time each) instead of 500, at 10x 5, at 20x 10. Every sim-time
node takes each ``/clock`` message (the take, rclpy's time-source callback, its timers
re-evaluated): five processes in the mission, each paying per message, not per sim second
(docs/orchestration.md has the measurement). The sensors and the truth are still published
every tick with their exact stamps, so between two ``/clock`` messages they are stamped up to
``k - 1`` ticks ahead of the other nodes' clocks (at most 20 ms of sim time at 5x): those nodes
take the age of an input as ``now - stamp`` clipped at 0 or only compare it with timeouts of
0.2 s and more. A sim-time timer fires at most once per ``/clock`` message (rcl skips the periods
it missed): at 5x the heading controller's 100 Hz watchdog runs 33 times per sim second (it steps
whole elapsed periods, ``core/trigger.periods_elapsed``, and its commands are computed per
heading anyway; one with ``compute_on: timer`` would compute only those 33 times: set
``clock_max_rate_hz`` above ``publish_rate_hz x realtime_factor`` for it), the planner's 20 Hz
follower still 20 times but up to 30 ms of sim time late;
a second plant on a sim-time timer (``publish_clock: false``, the ``graph.vehicles`` benchmark at
1x) would lose steps above 2x. Measured: an idle sim-time node (EventsExecutor, a 100 Hz and a
20 Hz sim timer) costs 0.083-0.093 cores at 500 ``/clock`` messages per wall second and
0.041-0.044 at 167, the publisher 0.051-0.057 and 0.025-0.030 cores for 4 subscribers (A B A B,
10 s, load 4-5; docs/orchestration.md).

Decision (issue 18 aim 4, ``lockstep``, on by default): as the clock source the plant steps in
lockstep with the controller's fresh wheel commands and, with ``lockstep_odometry_topic``, with
the fusion's output the controller closes on (the rule and its bounds:
:mod:`mwcv_sim.core.lockstep`): no step more than ``lockstep_max_lag_s`` (+ the ``/clock``
granularity) ahead of them, each waiting at most ``lockstep_max_wait_s`` of wall time without
progress of the input (each message's arrival time is given to the rule), then free until the
input catches up or, if it did not stall, progresses. An overloaded machine then slows the simulation instead of making
the controller stale. Measured (``mwcv up mission --rate 5 --duration 60``, docs/orchestration.md):
stale share while tracking 34 % without (load 1), 0 % with (load 15, 0.9x reached); with a 50 ms
wall bound the stalls at load 6 ran the wait out 15 times a run (17 % stale), with 0.5 s 6
times at load 15 and no command stale, hence 0.5 s. A graph without a controller, or one whose controller holds, runs as before (nothing
fresh: no lock); a killed controller costs one wait.

Decision (issue 18 aim 4, ``pace_max_debt_s``): the clock source keeps sim time on a wall-clock
schedule from an absolute start (:mod:`mwcv_sim.core.pacing`): a timer call that comes late (rcl
skips the periods it missed) leaves the missed ticks due, up to ``pace_max_debt_s`` (0.1 s of
sim time); a longer stall, or a lockstep wait that ran out, drops the debt. Who makes the debt
up (``_lockstep_allows``): a plant none of whose lockstep inputs has spoken (no controller, no
fusion: the sensor graphs, a plant-only clock) in bursts of ``pace_max_burst`` (2)
ticks a call: alone asked 5x (one process, EventsExecutor, load 2-6) 4.63-4.97x with one tick
per call, 4.99-5.000x on the schedule. In the mission (a controller and the fusion locked to)
catching up ran the graph faster than asked whenever it was behind: under load it raised no
rate and tracked worse, so there the timer's one tick per call stays (the former pacing). A
catch-up of a tick per fresh command while the graph waited for the plant
(``pace_catch_up_when_idle``, 2026-12-18) gained nothing in any A/B, the lead's quiet-machine
one included (docs/orchestration.md), and was removed (graph12).

Decision (issue 18 aim 4, ``pace_timer_calls_per_tick`` and ``pace_catch_up_max_lead_s``,
graph13): above 2x real time the clock's timer is called twice a period, so a late call's tick
is taken by the next call half a period later instead of being lost (one tick per call still);
a tick that makes up time lost against the schedule (a late call's, or one a lockstep wait held
back) faster than asked (less than a period after the last tick) is taken only while every
input locked to is within ``pace_catch_up_max_lead_s`` (0.03 s; + the ``/clock`` granularity
for the wheel commands) of it, not the lockstep's 0.05 s + the granularity; a tick a period or
more after the last one has the lockstep's bound, as with one call a period. The plant's lead over the fusion's output is the loop's delay in sim time; making
up every held-back tick at twice the rate ran the plant to the lockstep's bound ahead of the
fusion, and the controller closing over up to 70 ms (its margin: 50 ms) rang: 0-8 command jumps
in the lead's four 5x missions against 0-1 with one call a period (measurements:
docs/orchestration.md). ``/diagnostics`` has the lead's distribution per input (``lead_ticks``;
the run summary its p50, p99 and the share of steps >= 50 ms ahead).
"""
from __future__ import annotations

import math
import time

import numpy as np
from geometry_msgs.msg import TwistStamped
from mwcv_msgs.msg import WheelCommands
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rosgraph_msgs.msg import Clock as ClockMsg

from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import typestore
from mwcv_msgs_py.codec import bag_types, clock_cdr, rclpy_types, stamp_from_cdr, stamp_ns as header_ns, wheel_array
from mwcv_msgs_py import health as H
from mwcv_msgs_py.diagnostics import Updater
from mwcv_msgs_py.node_util import Param, declare_all, never_called, run, take_all, take_node
from mwcv_msgs_py.qos import profile
from mwcv_msgs_py.plant_model import THESIS_TFS, WHEELS, HeadingPlant, PlantModel
from mwcv_sim.core.lockstep import Lockstep
from mwcv_sim.core.pacing import Pacer, max_debt_ticks
from mwcv_sim.core.sensors import SENSOR_PARAMS, SensorSuite, truth_from_plant
from mwcv_sim.msgs import imu_cdr, odom_cdr, odom_msg, sensor_messages

PARAMS = [
    *[Param(f"tf_{w}_num", list(THESIS_TFS[w][0]), "deg per command unit", f"G_{w.upper()} numerator, descending powers of s (thesis Sec. 7.5)", read_only=True) for w in WHEELS],
    *[Param(f"tf_{w}_den", list(THESIS_TFS[w][1]), "", f"G_{w.upper()} denominator, descending powers of s", read_only=True) for w in WHEELS],
    Param("rate_hz", 200.0, "Hz", "plant integration rate (exact ZOH steps)", 1.0, 10000.0, read_only=True),
    Param("publish_rate_hz", 100.0, "Hz", "ground-truth (and /clock) publish rate; a divisor of rate_hz", 1.0, 2000.0, read_only=True),
    Param("actuator_limit", 3.0, "plant input unit", "per-wheel command limit (assumption: the thesis gives none)", 1e-6, 1e6),
    Param("speed_mps", 1.5, "m/s", "initial forward speed (constant without speed commands)", 0.0, 50.0),
    Param("speed_command_enabled", False, "", "follow the forward speed commanded on cmd_vel", read_only=True),
    Param("max_accel_mps2", 0.5, "m/s^2", "acceleration/braking limit towards the commanded speed", 1e-3, 100.0),
    Param("max_speed_mps", 10.0, "m/s", "commanded speeds are clipped to [0, this]", 0.0, 50.0),
    Param("speed_command_timeout_s", 0.5, "s", "a speed command older than this (sim time) brakes to 0", 0.01, 60.0),
    Param("initial_x_m", 0.0, "m", "initial x in map (east)"),
    Param("initial_y_m", 0.0, "m", "initial y in map (north)"),
    Param("initial_yaw_rad", 0.0, "rad", "initial yaw in map, CCW from east", -math.pi, math.pi),
    Param("publish_clock", False, "", "drive /clock (the other nodes then run with use_sim_time)", read_only=True),
    Param("realtime_factor", 1.0, "", "sim seconds per wall second when publishing /clock", 0.01, 100.0, read_only=True),
    # issue 18: /clock goes to every sim-time node, and each message costs every one of them a
    # take, the time source's callback and the re-evaluation of its timers (decision: module docstring)
    Param("clock_max_rate_hz", 200.0, "Hz", "publish_clock: at most this many /clock messages per WALL second; "
          "above it every k-th tick's (k = ceil(publish_rate_hz x realtime_factor / this))", 1.0, 10000.0,
          read_only=True),
    # issue 18 aim 4: overload slows the simulation instead of making the controller stale
    # (decision and rule: mwcv_sim/core/lockstep.py; the default: module docstring)
    Param("lockstep", True, "", "publish_clock: do not run ahead of the newest fresh wheel command (status OK or "
          "SATURATED) by more than lockstep_max_lag_s of sim time; off: the wall rate whatever the controller does",
          read_only=True),
    Param("lockstep_max_lag_s", 0.05, "s", "lockstep: largest sim-time lead over the newest fresh command's stamp, "
          "beyond the /clock granularity (k - 1 ticks at clock_every k); more than one tick", 0.0, 10.0,
          read_only=True),
    Param("lockstep_odometry_topic", "", "", "lockstep: also lock to this nav_msgs/Odometry topic's stamps (the "
          "fusion's output the controller closes on, predicted to the newest IMU sample; empty: off)", read_only=True),
    # issue 18 aim 4: sim time against wall time from an absolute start, missed ticks caught up
    # (decision and measurement: mwcv_sim/core/pacing.py and the module docstring)
    Param("pace_max_debt_s", 0.1, "s", "publish_clock: the largest sim time caught up after the plant fell behind "
          "its wall-clock schedule (late timer calls, lockstep waits); beyond it the schedule restarts and the "
          "simulation slows; below one tick: one tick per timer call, missed ones dropped (before 2026-12-18)",
          0.0, 10.0, read_only=True),
    Param("pace_max_burst", 2, "ticks", "publish_clock: most ticks one timer call takes when catching up (the "
          "plant holds one wheel command over them: a sample-and-hold of that many ticks for the loop)", 1, 1000,
          read_only=True),
    Param("pace_timer_calls_per_tick", 0, "", "publish_clock: timer calls per tick period (0: 2 above 2x real "
          "time, else 1); a call with no tick due returns at once, so a call that came late leaves its tick to the "
          "next one a fraction of a period later (in lockstep graphs, where a call takes at most one tick, the tick "
          "is no longer lost)", 0, 10, read_only=True),
    Param("pace_catch_up_max_lead_s", 0.03, "s", "lockstep, pace_timer_calls_per_tick >= 2: a tick that makes up "
          "time lost against the schedule faster than asked (less than a period after the last) is taken only while "
          "every input is within this sim time of it (the wheel commands: + the /clock granularity, or with the "
          "odometry lock lockstep_max_lag_s); any other "
          "tick has lockstep_max_lag_s", 0.0, 10.0, read_only=True),
    # graph13: the held variant, smoother under load but slower there (docs/orchestration.md)
    Param("pace_catch_up_hold", False, "", "pace_catch_up_max_lead_s for every tick taken behind the schedule, also "
          "one a period after the last (the plant then never leads a lagging graph by more than it)", read_only=True),
    Param("lockstep_max_wait_s", 0.5, "s", "lockstep: largest WALL time one step waits without progress of the "
          "input (a newer stamp; at most 10 x this in all); then the plant runs free (said in /diagnostics) until "
          "the input catches up", 0.0, 10.0, read_only=True),
    Param("command_timeout_s", 0.5, "s", "wheel commands older than this (sim time) are replaced by zero", 0.0, 60.0),
    # off by default: the clock source's 100 Hz is the graph's pace, and every /tf subscriber would
    # deserialize the truth too; turn it on to see the truth next to the estimate in RViz/Foxglove
    Param("publish_tf", False, "", "publish map -> truth/base_link on /tf with the ground truth", read_only=True),
    Param("truth_frame_prefix", C.TRUTH_PREFIX, "", "prefix of the truth's body frame (child of map)", read_only=True),
    Param("diag_realtime_warn", 0.9, "", "WARN when the real-time factor reached is below this share of the target",
          0.0, 1.0, read_only=True),
    # the sensor emulators (defaults and units: mwcv_sim.core.sensors.SENSOR_PARAMS, docs/sim.md)
    *[Param(name, default, unit, desc, lo, hi, read_only=True) for name, default, unit, desc, lo, hi in SENSOR_PARAMS],
]
_SENSOR_NAMES = [sp[0] for sp in SENSOR_PARAMS]
_FRESH = (WheelCommands.STATUS_OK, WheelCommands.STATUS_SATURATED)  # computed on a fresh heading


def clock_every(publish_rate_hz: float, realtime_factor: float, max_rate_hz: float) -> int:
    """Ticks per ``/clock`` message: the smallest ``k`` with ``publish_rate_hz x realtime_factor / k``
    at most ``max_rate_hz`` (1 when every tick fits)."""
    ticks_per_wall_s = publish_rate_hz * realtime_factor
    return max(1, math.ceil(ticks_per_wall_s / max_rate_hz - 1e-9))


class PlantNode(Node):
    def __init__(self) -> None:
        super().__init__("plant")
        p = declare_all(self, PARAMS)
        model = PlantModel({w: (p[f"tf_{w}_num"], p[f"tf_{w}_den"]) for w in WHEELS})
        self.dt_s = 1.0 / p["rate_hz"]
        self.substeps = int(round(p["rate_hz"] / p["publish_rate_hz"]))
        if self.substeps < 1 or abs(self.substeps * p["publish_rate_hz"] - p["rate_hz"]) > 1e-6 * p["rate_hz"]:
            raise ValueError(f"publish_rate_hz ({p['publish_rate_hz']:g}) must divide rate_hz ({p['rate_hz']:g})")
        self.plant = HeadingPlant(model, self.dt_s, p["actuator_limit"], p["speed_mps"],
                                  p["initial_x_m"], p["initial_y_m"], p["initial_yaw_rad"], p["max_accel_mps2"])
        self.max_speed = p["max_speed_mps"]
        self.speed_cmd_timeout_ns = int(p["speed_command_timeout_s"] * 1e9)
        self._v_cmd: float | None = None
        self._v_stamp_ns: int | None = None
        self.speed_command = p["speed_command_enabled"]
        self.cmd_timeout_ns = int(p["command_timeout_s"] * 1e9)
        self._u = np.zeros(4)
        self._u_stamp_ns: int | None = None
        self.publish_clock = p["publish_clock"]
        self.locks: dict[str, Lockstep] = {}  # the clock source's lockstep per input (publish_clock and lockstep)
        self._lock_sub = None
        self.sensors = SensorSuite({k: p[k] for k in _SENSOR_NAMES}, p["rate_hz"])
        self._k = 0  # plant steps since start
        self._prev_speed = self.plant.speed_mps
        self.add_on_set_parameters_callback(self._on_set)
        self.get_logger().info(
            f"ROMWCV plant at {p['rate_hz']:.0f} Hz, actuator limit {p['actuator_limit']:g}: "
            f"holds at most {model.max_holdable_heading_deg(p['actuator_limit']):.2f} deg of heading "
            f"(sum |G_i(0)| = {np.sum(np.abs(model.dc_gains())):.2f} deg per unit)")
        self._cdr = typestore().serialize_cdr  # messages of every tick go out as CDR (decision above)
        self.pub_odom = self.create_publisher(Odometry, C.GROUND_TRUTH.rel, profile(C.GROUND_TRUTH))
        self.truth_frame = p["truth_frame_prefix"] + C.FRAME_BASE
        self.pub_tf = None
        if p["publish_tf"]:
            from tf2_msgs.msg import TFMessage
            self._TFMessage = TFMessage
            self.pub_tf = self.create_publisher(TFMessage, C.TF.name, profile(C.TF))
        self.diag = Updater(self)
        self.rate_cmd = self.diag.rate(C.WHEEL_CMD.name, 0.0, stale_s=max(1.0, self.cmd_timeout_ns / 1e9),
                                       required=False)
        self.target_rtf = p["realtime_factor"] if p["publish_clock"] else 1.0
        self.diag_rtf_warn = p["diag_realtime_warn"]
        self._rtf_mark: tuple[float, int] | None = None  # (wall s, sim ns) at the last check
        self.diag.add("simulation", self._diag_sim)
        self.create_subscription(WheelCommands, C.WHEEL_CMD.rel, self._on_cmd, profile(C.WHEEL_CMD))
        if self.speed_command:
            self.plant.speed_setpoint_mps = self.plant.speed_mps  # until the first command
            self.create_subscription(TwistStamped, C.CMD_VEL.rel, self._on_cmd_vel, profile(C.CMD_VEL))
        self.sensor_pubs = {}
        for topic, on in ((C.IMU, self.sensors.imu), (C.COMPASS, self.sensors.compass),
                          (C.GNSS_RAW, self.sensors.gnss), (C.GPS_FIX, self.sensors.gnss),
                          (C.GPS_VEL, self.sensors.gnss), (C.VEHICLE_SPEED, self.sensors.odometer)):
            if on is not None:
                self.sensor_pubs[topic.name] = self.create_publisher(rclpy_types(topic.type), topic.rel,
                                                                     profile(topic))
        self._pub_imu = self.sensor_pubs.get(C.IMU.name)
        sp = self.sensors.params
        self.get_logger().info(
            f"sensors: imu {'%g Hz' % sp['imu_rate_hz'] if self.sensors.imu else 'off'}, compass "
            f"{'%g Hz' % sp['compass_rate_hz'] if self.sensors.compass else 'off'}, gnss "
            f"{'%g Hz' % sp['gnss_rate_hz'] if self.sensors.gnss else 'off'} (seed {sp['seed']}, datum "
            f"{sp['datum_lat_deg']:.4f} {sp['datum_lon_deg']:.4f} {sp['datum_alt_m']:.1f} m)")
        if self.publish_clock:
            self.sim_ns = 0
            self.pub_clock = self.create_publisher(ClockMsg, C.CLOCK.name, profile(C.CLOCK))
            self.clock_every = clock_every(p["publish_rate_hz"], p["realtime_factor"], p["clock_max_rate_hz"])
            self._ticks = 0
            if self.clock_every > 1:
                self.get_logger().info(
                    f"/clock every {self.clock_every} ticks ({self.clock_every * self.substeps * self.dt_s * 1e3:.0f} ms "
                    f"of sim time, {p['publish_rate_hz'] * p['realtime_factor'] / self.clock_every:.0f} per wall "
                    f"second; clock_max_rate_hz {p['clock_max_rate_hz']:g})")
            if p["lockstep"]:
                period_ns = self.substeps * int(round(self.dt_s * 1e9))
                if p["lockstep_max_lag_s"] * 1e9 <= period_ns:
                    raise ValueError(f"lockstep_max_lag_s ({p['lockstep_max_lag_s']:g}) must exceed one tick "
                                     f"({period_ns * 1e-9:g} s)")
                # the controllers' clocks advance in /clock messages: k - 1 ticks more than the lag
                granularity = (self.clock_every - 1) * period_ns
                bound = int(p["lockstep_max_lag_s"] * 1e9) + granularity
                # the catch-up bound (pace_catch_up_max_lead_s, graph13): the wheel commands are
                # stamped with the controller's /clock time (k - 1 ticks of granularity too), the
                # fusion's output with the IMU sample's (the plant's own tick: none). With the
                # odometry lock (the mission) that one bounds the loop's delay and the wheel
                # commands keep the lockstep's bound: the controller stamps a command with its
                # clock, which lags the plant by the /clock granularity and its delivery, and when
                # it has answered the newest heading it publishes nothing until the plant ticks
                # again; a tighter bound on those stamps held the plant for a command that could
                # not come until the 0.5 s wait ran out (bench.scale rtf at 5x, load 11-13: 5-11
                # timeouts on /wheel_cmd against main's 0-2; the lead's bags: the controller's
                # last commands stamped 7.59 s, its headings up to 7.66 s, the plant at 7.66 s)
                catch_up = int(p["pace_catch_up_max_lead_s"] * 1e9)
                wheel_catch_up = bound if p["lockstep_odometry_topic"] else catch_up + granularity
                self.locks[C.WHEEL_CMD.name] = Lockstep(bound, p["lockstep_max_wait_s"], wheel_catch_up, period_ns)
                if p["lockstep_odometry_topic"]:  # taken raw on the tick, only its stamp read
                    self._lock_take = take_node(self, "lockstep")
                    topic = self.resolve_topic_name(p["lockstep_odometry_topic"])
                    self._lock_sub = self._lock_take.create_subscription(Odometry, topic, never_called,
                                                                         qos_profile_sensor_data, raw=True)
                    self._lock_odom = topic
                    self.locks[topic] = Lockstep(bound, p["lockstep_max_wait_s"], catch_up, period_ns)
                self._lock_marks = {n: (0, 0.0) for n in self.locks}  # (timeouts, waited s) at the last diagnostics
                self.get_logger().info(
                    f"lockstep on {', '.join(self.locks)}: at most {bound * 1e-9:.3f} s of sim time ahead of the newest "
                    f"stamp, waiting at most {p['lockstep_max_wait_s'] * 1e3:.0f} ms of wall time per step")
            wall = Clock(clock_type=ClockType.STEADY_TIME)
            tick_s = self.substeps * self.dt_s
            # the schedule's tick 0 is the timer's creation (both CLOCK_MONOTONIC): its calls fall
            # on the schedule's deadlines (rcl's next call time is creation + k periods)
            self.pacer = Pacer(tick_s / p["realtime_factor"], max_debt_ticks(p["pace_max_debt_s"], tick_s),
                               time.monotonic(), p["pace_max_burst"])
            # pace_timer_calls_per_tick (issue 18 aim 4, the lead, 2026-12-18): in a lockstep graph a
            # call takes at most one tick (bursts made the commands rougher: docs/orchestration.md),
            # so with one call a period every call the executor serves later than a period loses
            # its tick: the mission asked 5x reached 4.66-4.89x on a quiet machine. With 2 a second
            # call half a period later takes the tick still due (one with nothing due returns after
            # Pacer.due). The lead's quiet-machine A/B (14:12-14:16, 4 mission pairs at 5x): 4.57-5.00x
            # against 4.65-4.89x, but 0-8 command jumps against 0-1: two calls a period made up
            # every tick the lockstep had held back at twice the rate asked, the plant ran to the
            # lockstep's bound ahead of the fusion (recorder takes with the fusion >= 50 ms behind
            # the plant: 2-32 % against 0.6-9 %) and the loop, closing over that delay, rang. Now
            # a tick that makes up lost time waits for every input to be within its catch-up bound
            # (pace_catch_up_max_lead_s; _lockstep_allows), so 2 is the default above 2x real time
            # (0: automatic). At 2x and below the period (5-10 ms) is rarely missed (2x 0.999x,
            # 1x 1.000x, graph11), so one call: the 1x and 2x graphs are unchanged, without the
            # 100 empty calls per sim s a second call costs (docs/orchestration.md, graph13).
            n = int(p["pace_timer_calls_per_tick"]) or (2 if p["realtime_factor"] > 2.0 else 1)
            self.pace_calls = n
            self._last_tick_wall: float | None = None  # wall time of the last tick (a catch-up runs faster)
            self.pace_hold = bool(p["pace_catch_up_hold"])
            self._timer_calls = 0
            self.create_timer(tick_s / p["realtime_factor"] / n, self._pace_timer, clock=wall)
        else:
            self.create_timer(self.substeps * self.dt_s, self._tick)

    def _on_set(self, params):
        from rcl_interfaces.msg import SetParametersResult
        for prm in params:
            if prm.name == "actuator_limit":
                self.plant.actuator_limit = float(prm.value)
            elif prm.name == "speed_mps":
                self.plant.speed_mps = float(prm.value)
            elif prm.name == "command_timeout_s":
                self.cmd_timeout_ns = int(prm.value * 1e9)
            elif prm.name == "max_accel_mps2":
                self.plant.max_accel_mps2 = float(prm.value)
            elif prm.name == "max_speed_mps":
                self.max_speed = float(prm.value)
            elif prm.name == "speed_command_timeout_s":
                self.speed_cmd_timeout_ns = int(prm.value * 1e9)
        return SetParametersResult(successful=True)

    def _on_cmd(self, msg: WheelCommands) -> None:
        u = wheel_array(msg)
        if not np.all(np.isfinite(u)):
            self.get_logger().warn("non-finite wheel command ignored", throttle_duration_sec=5.0)
            return
        self._u = u
        self._u_stamp_ns = header_ns(msg.header)
        self.rate_cmd.tick(self.diag.now_ns())
        lock = self.locks.get(C.WHEEL_CMD.name)
        if lock is not None:
            lock.on_input(self._u_stamp_ns, self._next_step_ns(), msg.status in _FRESH, time.monotonic())
            if any(lk.waiting for lk in self.locks.values()):  # the step waited for: now, not a period later
                self._pace()

    def _on_cmd_vel(self, msg: TwistStamped) -> None:
        v = msg.twist.linear.x
        if not math.isfinite(v):
            self.get_logger().warn("non-finite speed command ignored", throttle_duration_sec=5.0)
            return
        self._v_cmd = min(max(v, 0.0), self.max_speed)  # forward only: the heading model has no reverse
        self._v_stamp_ns = header_ns(msg.header)

    def _next_step_ns(self) -> int:
        return self.sim_ns + self.substeps * int(round(self.dt_s * 1e9))

    def _lockstep_allows(self, burst: bool = False, behind: bool = False) -> bool:
        """Whether every input locked to lets the next step go (mwcv_sim/core/lockstep.py).

        ``burst``: the step is one more than one in this timer call (the pacing's catch-up in
        bursts, :mod:`mwcv_sim.core.pacing`). With no input spoken yet (a plant without a
        controller or fusion) it goes, in bursts of up to ``pace_max_burst`` a call; once one has
        spoken, never (the tick stays due, no wait). Decision (measured, docs/orchestration.md):
        in the mission no burst variant reached a higher rate than one tick per call, and
        those that ran the graph as fast as the lockstep let it (bursts of 2 ticks a call; a tick
        per fresh command) tracked worse (RMS +0.06 to +0.5 deg in seven A B pairs) and once left
        a controller already behind (holding HOLD_STALE, whose commands do not lock) stale for
        7.6 s of sim time; a tick per fresh command only while the graph waited for the plant
        (``pace_catch_up_when_idle``, removed by graph12) gained nothing on a quiet machine
        either (4.55, 4.62x against 4.73, 4.53x) and cost the fusion ~6 % more CPU per sim s.

        ``behind``: the step makes up time lost against the schedule faster than asked (more
        than the tick of the current period due, with ``pace_timer_calls_per_tick`` >= 2, less
        than a period after the last tick); every input locked to is asked with its catch-up bound
        (``pace_catch_up_max_lead_s``): the plant runs faster than asked only while the graph
        keeps up (decision: the module docstring, graph13)."""
        to_ns = self._next_step_ns()
        if self._lock_sub is not None:
            raw = take_all(self._lock_sub)
            if raw:
                self.locks[self._lock_odom].on_input(stamp_from_cdr(raw[-1]), to_ns, wall_s=time.monotonic())
        if burst and (self._u_stamp_ns is not None or any(lk.newest_ns is not None for lk in self.locks.values())):
            return False  # a controller or the fusion has spoken: one tick per timer call
        if behind and not self.pace_hold and not all(lk.within_catch_up(to_ns) for lk in self.locks.values()):
            # not now, and no wait: asked again at the next call, under the lockstep's bound once a
            # period has passed since the last tick (the waits and timeouts count the lockstep's)
            return False
        behind = behind and self.pace_hold
        wall = time.monotonic()
        ok = True
        for name, lock in self.locks.items():
            timeouts = lock.timeouts
            ok = lock.may_step(to_ns, wall, behind) and ok  # every input asked: each keeps its own wait
            if lock.timeouts != timeouts:
                self.get_logger().warn(
                    f"lockstep: nothing new on {name} within {lock.max_wait_s * 1e3:.0f} ms of wall time at sim "
                    f"{self.sim_ns * 1e-9:.3f} s (newest {lock.newest_ns * 1e-9:.3f} s): running free until it "
                    f"catches up ({lock.timeouts} times)", throttle_duration_sec=2.0)
        return ok

    def _now_ns(self) -> int:
        return self.sim_ns if self.publish_clock else self.get_clock().now().nanoseconds

    def _pace_timer(self) -> None:
        """The clock timer's call: :meth:`_pace`, except that with several calls a period a step
        waiting for a lockstep input is asked again once a period (as with one call), not at
        every call: a refused step costs a take of the odometry and the checks, and under load the
        waits are most of the calls (this machine, load 11-13, bench.scale rtf at 5x: the plant
        0.192 CPU s per sim s at 0.75x with the waits asked every half period, main's 0.103 at
        1.87x; one pair, the rates differ, graph13)."""
        self._timer_calls += 1
        if self.pace_calls > 1 and self._timer_calls % self.pace_calls and any(lk.waiting for lk in self.locks.values()):
            return
        self._pace()

    def _pace(self) -> None:
        """The clock source's timer (and a command the lockstep waited for): every tick due on the
        wall-clock schedule (:mod:`mwcv_sim.core.pacing`), each one the lockstep allows; the first
        is the timer's, the others a catch-up in a burst. With ``pace_timer_calls_per_tick`` >= 2
        a tick taken while more than one is due makes up lost time: within the catch-up bound."""
        n = self.pacer.due(time.monotonic())
        for i in range(n):
            if self.locks:
                timeouts = sum(lk.timeouts for lk in self.locks.values())
                # a catch-up: more than this period's tick due, and less than a period since the
                # last tick (faster than asked); a tick a period or more after the last one is no
                # faster than one call a period would go: the lockstep's bound (decision: docstring)
                wall = time.monotonic()
                behind = (self.pace_calls > 1 and self.pacer.debt - i >= 2 and (self.pace_hold or (
                    self._last_tick_wall is not None and wall - self._last_tick_wall < 0.9 * self.pacer.period_s)))
                if not self._lockstep_allows(burst=i > 0, behind=behind):
                    return  # waiting for the controller (lockstep): asked again at the next call or command
                if sum(lk.timeouts for lk in self.locks.values()) != timeouts:  # a wait ran out: no burst
                    self._tick()
                    self.pacer.took()
                    self._last_tick_wall = time.monotonic()
                    self.pacer.restart(time.monotonic())
                    return
            self._tick()
            self.pacer.took()
            self._last_tick_wall = time.monotonic()
            for lk in self.locks.values():
                lk.took(self.sim_ns)  # the loop delay's distribution (/diagnostics)

    def _tick(self) -> None:
        """One publish period: ``substeps`` exact plant steps with the latest command held."""
        step_ns = int(round(self.dt_s * 1e9))
        t0 = self.sim_ns if self.publish_clock else self._now_ns() - self.substeps * step_ns
        fresh = self._u_stamp_ns is not None and t0 - self._u_stamp_ns <= self.cmd_timeout_ns
        u = self._u if fresh else np.zeros(4)
        if self.speed_command and self._v_stamp_ns is not None:  # before any command: keep speed_mps
            v_fresh = t0 - self._v_stamp_ns <= self.speed_cmd_timeout_ns
            self.plant.speed_setpoint_mps = self._v_cmd if v_fresh else 0.0
        outputs = []
        for i in range(self.substeps):
            self.plant.step(u)
            self._k += 1
            if self.sensor_pubs:
                truth = truth_from_plant(self.plant, self._k * self.dt_s, self._prev_speed)
                for kind, data in self.sensors.step(self._k, truth):
                    outputs.append((t0 + (i + 1) * step_ns, kind, data))
                for data in self.sensors.step_odometer(self._k, truth):  # wheel speed, vehicle/speed
                    outputs.append((t0 + (i + 1) * step_ns, "odom", data))
            self._prev_speed = self.plant.speed_mps
        if self.publish_clock:
            self.sim_ns += self.substeps * step_ns
            self._ticks += 1
            if self._ticks % self.clock_every == 0:  # bounded wall rate (clock_max_rate_hz, docstring)
                self.pub_clock.publish(clock_cdr(self.sim_ns))
        self._publish(self._now_ns())
        for stamp_ns, kind, data in outputs:
            if kind == "imu":  # every tick: written as CDR directly (mwcv_sim/msgs.py)
                self._pub_imu.publish(imu_cdr(stamp_ns, data))
                continue
            for topic, msg in sensor_messages(bag_types, stamp_ns, kind, data):
                self.sensor_pubs[topic].publish(bytes(self._cdr(msg, C.BY_NAME[topic].type)))

    def _publish(self, now_ns: int) -> None:
        args = (now_ns, self.plant.pos[0], self.plant.pos[1], self.plant.yaw_rad, self.plant.speed_mps,
                self.plant.yaw_rate_radps, self.truth_frame)
        self.pub_odom.publish(odom_cdr(*args))
        if self.pub_tf is not None:  # off by default: built the rclpy way
            from geometry_msgs.msg import TransformStamped
            m = odom_msg(rclpy_types, *args)
            t = TransformStamped(header=m.header, child_frame_id=self.truth_frame)
            t.transform.translation.x, t.transform.translation.y = m.pose.pose.position.x, m.pose.pose.position.y
            t.transform.rotation = m.pose.pose.orientation
            self.pub_tf.publish(self._TFMessage(transforms=[t]))

    def _diag_sim(self, st: H.Status, now_ns: int) -> None:
        """Real-time factor: sim time advanced per wall second since the last check; the lockstep."""
        wall = time.monotonic()
        sim = self._now_ns()
        st.add("plant_steps", self._k)
        st.add("speed_mps", self.plant.speed_mps)
        if self._rtf_mark is not None and wall > self._rtf_mark[0]:
            rtf = (sim - self._rtf_mark[1]) / 1e9 / (wall - self._rtf_mark[0])
            st.add("realtime_factor", rtf)
            st.add("realtime_factor_target", self.target_rtf)
            held = ""
            if self.locks:
                waited = max(lk.waited_s - self._lock_marks[n][1] for n, lk in self.locks.items())
                share = waited / (wall - self._rtf_mark[0])
                st.add("lockstep_wall_share_waited", share)
                if share > 0.01:
                    held = f", {share:.0%} of the wall time waiting for the controller (lockstep)"
            if rtf < self.diag_rtf_warn * self.target_rtf:
                st.merge(H.WARN, f"simulation at {rtf:.2f}x real time, target {self.target_rtf:g}x "
                                 f"(machine overloaded: every sensor runs slow in wall time{held})")
            else:
                st.message = f"{rtf:.2f}x real time"
        self._rtf_mark = (wall, sim)
        if self.locks:
            st.add("lockstep_tick_s", self.substeps * self.dt_s)
        for name, lock in self.locks.items():
            st.add(f"lockstep {name} state", lock.state)
            st.add(f"lockstep {name} waits", lock.waits)
            st.add(f"lockstep {name} waited_s", lock.waited_s)
            st.add(f"lockstep {name} timeouts", lock.timeouts)
            # steps taken by their lead over the input's newest stamp, in ticks (0, 1, ... and the
            # last bin more): the loop delay's distribution (core/lockstep.py; report.clock_metrics)
            st.add(f"lockstep {name} lead_ticks", " ".join(map(str, lock.lead_counts)))
            if lock.timeouts > self._lock_marks[name][0]:
                st.merge(H.WARN, f"lockstep: nothing new on {name} within {lock.max_wait_s * 1e3:.0f} ms of wall time, "
                                 f"the simulation ran free ({lock.timeouts} times)")
            self._lock_marks[name] = (lock.timeouts, lock.waited_s)


def main(args=None) -> int:
    return run(PlantNode, args)
