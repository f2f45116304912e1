"""ROS node: the four-wheel heading controllers (thin wrapper over mwcv_heading_ctrl.core).

One node, ``heading_ctrl``; the parameter ``controller`` selects the design
(:mod:`mwcv_heading_ctrl.core.designs`): ``pid`` (Table 8-1), ``fuzzy`` (Sec. 8.2),
``hinf_published`` (eq. 9-7..9-13), ``hinf_synth`` (re-synthesis from eq. 9-6..9-12),
``alloc`` (beyond the thesis: allocation across the wheels, respects the actuator limit),
``mpc`` (beyond the thesis: model-predictive control with the limit as constraints, issue 21).

Subscribes the continuous state estimate ``odometry/local`` (nav_msgs/Odometry in ``odom``,
REP-105: it never jumps at a GNSS update, so neither do the P and D terms; remap it to
``ground_truth/odom`` to close the loop on the simulator's truth) and ``heading_ref``
(mwcv_msgs/HeadingReference, latched or volatile publishers); publishes ``wheel_cmd``
(mwcv_msgs/WheelCommands) and ``/diagnostics`` (input rates, saturation and HOLD_STALE shares).

Event-driven (issue 18, ``compute_on: odometry``, the default): a command is computed as soon as
a new heading arrives (decimated to ``rate_hz``; a missed message counts as held-input steps,
:func:`~mwcv_heading_ctrl.core.trigger.steps_due`), so a fresh heading no longer waits up to a
timer period; the timer at ``rate_hz`` is only the watchdog that publishes the safe command while
the input is stale or missing. A heading that stalls and then arrives in a burst is stepped message
by message (the timer version stepped once on the newest of the burst, a jump of several samples'
heading change). The control instant of a heading is its stamp: the reference is carried to it
too, so a late heading does not shift the error by the reference's motion over the delay. While
no heading arrives, from ``predict_after_s`` to ``predict_max_s`` after the last one's stamp, the
watchdog steps each period on that heading carried with the ch.7 plant model driven by the
commands this node published (``predict_model``; else with its yaw rate), so the loop stays closed
on the model through a gap of the fusion's output; the late sample's prediction error is then
blended in over ``predict_blend_s``, at most ``predict_blend_rate_degps``, instead of stepping
the commands (:class:`~mwcv_heading_ctrl.core.predict.HeadingPredictor`). A heading after
missed ones steps the missed periods on itself carried back with the model (not on the held
inputs, which stepped the commands by two periods' worth at once). ``compute_on: timer`` is the former
behaviour (the latency benchmark's baseline).
A reference jump of at most ``ref_blend_max_deg`` (the follower's at each GNSS correction; in the
mission also its goal heading) is blended in over ``ref_blend_s``, at most ``ref_blend_rate_degps``
(:class:`~mwcv_heading_ctrl.core.trigger.ReferenceBlend`).

Frames: the reference's yaw is in its header frame. The follower publishes it in the
measurement's frame (``odom``); a reference in ``map_frame`` (a user, the step-profile
reference node) while the measurement is in another frame is turned into that frame with the
latest ``map -> <frame>`` yaw from ``/tf`` (subscribed only once such a reference arrives; until a
transform is known the command holds, HOLD_STALE). A reference with an empty frame is taken in
the measurement's frame. Between two references the controllers carry the last one forward
with its ``yaw_rate_radps`` for at most ``ref_extrapolate_s`` (the follower's 20 Hz staircase
becomes a ramp: a 0.5 deg step every 50 ms kicked the commands by ~0.8 units, measured).

Safe behaviour: before the first reference, or when the heading is older than
``stale_timeout_s``, the commands are zero (neutral steering) with status HOLD_STALE and the
controller state frozen; a non-finite heading or reference gives zero commands with status
INVALID_INPUT. With ``stale_hold_last_s`` > 0 a stale heading first holds the last command for
that long (status HOLD_STALE too) and only then goes to zero: on the ch.7 model zero steering
pulls the heading back to where the identification started (a type-0 model), so bridging a
short dropout of the fused heading with a zero-order hold is the smaller disturbance; the
follower stops the vehicle when the pose stays stale. When fresh input returns, the controller
restarts bumplessly from the command it last applied; so it does after a heading more than
``stale_timeout_s`` after the previous one even when the watchdog never saw the input stale (the
node itself stalled under load, its clock too: :func:`~mwcv_heading_ctrl.core.trigger.stale_gap`).

At start-up the node checks the sampled loop of all four wheels together (the controller at
``rate_hz`` on the ch.7 plant, with ``assumed_delay_steps`` of transport delay; for the fuzzy
controllers their local linearisation at zero error), logs the largest stable sample time and
refuses to start (exit code 2, the limit in the message) when the loop would be unstable.

``quantize_heading_deg`` / ``quantize_command`` round the heading and the commands to a step,
like the integer serial link of the thesis's processor-in-the-loop runs (0: off).

``mpc``: a QP that fails or takes longer than ``mpc_time_budget_s`` gives the saturated
``alloc`` command for that step (the core does the switch); such a command is published with
``controller`` = ``mpc:fallback`` (the message has no status value for it) and counted: the
node logs the number of fallbacks and of steps when it has grown (at most every 10 s).
For ``mpc`` the start-up stability check is that of the unconstrained MPC with its observer
and that of the ``alloc`` fallback (both must be stable).
"""
from __future__ import annotations

import math

import numpy as np
from mwcv_msgs.msg import HeadingReference, WheelCommands
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rclpy.serialization import deserialize_message

from mwcv_heading_ctrl.core import designs
from mwcv_heading_ctrl.core.allocation import ALLOCATIONS
from mwcv_heading_ctrl.core.designs import CONTROLLERS, DEFAULTS, check_stability
from mwcv_heading_ctrl.core.predict import CommandModel, HeadingPredictor
from mwcv_heading_ctrl.core.trigger import ReferenceBlend, periods_elapsed, stale_gap, steps_due
from mwcv_msgs_py import contract as C
from mwcv_msgs_py.codec import odometry_heading_from_cdr, wheel_cmd_cdr
from mwcv_msgs_py.conv import quaternion_to_yaw, stamp_to_ns, wrap_pi
from mwcv_msgs_py.units import xyzw_to_yaw
from mwcv_msgs_py import health as H
from mwcv_msgs_py.diagnostics import Updater
from mwcv_msgs_py.node_util import Param, declare_all, run, subscribe_latched
from mwcv_msgs_py.qos import profile

PARAMS = [
    Param("controller", "pid", "", f"controller design: {' | '.join(CONTROLLERS)}", read_only=True),
    Param("rate_hz", 100.0, "Hz", "control rate", 1.0, 2000.0, read_only=True),
    Param("compute_on", "odometry", "", "odometry: a command per new heading, the timer only the stale-input "
          "watchdog | timer: a command per timer period", read_only=True),
    Param("actuator_limit", 3.0, "plant input unit", "per-wheel command clip", 1e-6, 1e6, read_only=True),
    Param("kp", DEFAULTS["kp"], "unit/deg", "pid: proportional gains R1 R2 L1 L2 (Table 8-1)", read_only=True),
    Param("ki", DEFAULTS["ki"], "unit/(deg s)", "pid: integral gains, parallel form (Table 8-1)", read_only=True),
    Param("kd", DEFAULTS["kd"], "unit s/deg", "pid: derivative gains (Table 8-1)", read_only=True),
    Param("derivative_filter_s", DEFAULTS["derivative_filter_s"], "s", "pid: derivative filter time constant",
          1e-4, 10.0, read_only=True),
    Param("pid_b", DEFAULTS["pid_b"], "", "pid: setpoint weight of the proportional term (2-DOF PID)", 0.0, 1.0,
          read_only=True),
    Param("pid_c", DEFAULTS["pid_c"], "", "pid: setpoint weight of the derivative term (0: on the measurement)",
          0.0, 1.0, read_only=True),
    Param("fuzzy_design", DEFAULTS["fuzzy_design"], "", "fuzzy: design YAML path ('' = the shipped designs/fuzzy.yaml)",
          read_only=True),
    Param("hinf_reduce_above_radps", DEFAULTS["hinf_reduce_above_radps"], "rad/s",
          "hinf_*: controller poles faster than this are residualised", 1.0, 1e12, read_only=True),
    Param("hinf_discretization", DEFAULTS["hinf_discretization"], "", "hinf_*: tustin | zoh", read_only=True),
    Param("alloc_kp", DEFAULTS["alloc_kp"], "deg/deg", "alloc: virtual proportional gain", 0.0, 1e4, read_only=True),
    Param("alloc_ki", DEFAULTS["alloc_ki"], "1/s", "alloc: virtual integral gain", 0.0, 1e4, read_only=True),
    Param("alloc_kd", DEFAULTS["alloc_kd"], "s", "alloc: virtual derivative gain (on the measurement)", 0.0, 1e3,
          read_only=True),
    Param("alloc_derivative_filter_s", DEFAULTS["alloc_derivative_filter_s"], "s", "alloc: derivative filter",
          1e-4, 10.0, read_only=True),
    Param("alloc_method", DEFAULTS["alloc_method"], "", f"alloc: wheel allocation {' | '.join(ALLOCATIONS)}",
          read_only=True),
    Param("alloc_r2_lag_s", DEFAULTS["alloc_r2_lag_s"], "s", "alloc: lag on R2's share (its RHP zero), 0 = none",
          0.0, 100.0, read_only=True),
    Param("mpc_horizon_steps", DEFAULTS["mpc_horizon_steps"], "samples", "mpc: prediction horizon N", 1, 1000,
          read_only=True),
    Param("mpc_q", DEFAULTS["mpc_q"], "1/deg^2", "mpc: weight of the squared heading error", 1e-9, 1e9, read_only=True),
    Param("mpc_r", DEFAULTS["mpc_r"], "1/unit^2", "mpc: weight of the squared command deviation from its target",
          0.0, 1e9, read_only=True),
    Param("mpc_s", DEFAULTS["mpc_s"], "1/unit^2", "mpc: weight of the squared command change per sample", 0.0, 1e9,
          read_only=True),
    Param("mpc_rate_limit", DEFAULTS["mpc_rate_limit"], "unit/s", "mpc: command rate limit per wheel, 0 = none",
          0.0, 1e9, read_only=True),
    Param("mpc_sigma_u", DEFAULTS["mpc_sigma_u"], "unit", "mpc observer: input noise per wheel", 0.0, 1e3,
          read_only=True),
    Param("mpc_sigma_d", DEFAULTS["mpc_sigma_d"], "deg", "mpc observer: output-disturbance random walk per sample",
          1e-9, 1e3, read_only=True),
    Param("mpc_sigma_y", DEFAULTS["mpc_sigma_y"], "deg", "mpc observer: heading measurement noise", 1e-9, 1e3,
          read_only=True),
    Param("mpc_time_budget_s", DEFAULTS["mpc_time_budget_s"], "s", "mpc: a slower solve falls back to alloc",
          1e-6, 10.0, read_only=True),
    Param("mpc_max_iter", DEFAULTS["mpc_max_iter"], "", "mpc: OSQP iteration cap (reached: fallback)", 1, 100000,
          read_only=True),
    Param("mpc_eps", DEFAULTS["mpc_eps"], "", "mpc: OSQP absolute and relative tolerance", 1e-9, 1.0,
          read_only=True),
    Param("quantize_heading_deg", 0.0, "deg", "round the heading to this step (serial-link analogue), 0 = off",
          0.0, 10.0, read_only=True),
    Param("quantize_command", 0.0, "plant input unit", "round the commands to this step, 0 = off", 0.0, 10.0,
          read_only=True),
    Param("stale_timeout_s", 0.2, "s", "heading older than this holds a safe command", 0.001, 60.0),
    Param("stale_hold_last_s", 0.0, "s", "stale heading: hold the last command this long before zero (0: zero at once)",
          0.0, 60.0),
    Param("assumed_delay_steps", 1, "samples", "transport delay assumed by the stability check", 0, 10, read_only=True),
    Param("map_frame", C.FRAME_MAP, "", "frame of references converted with /tf when the measurement is in another",
          read_only=True),
    Param("ref_blend_s", 0.2, "s", "a reference jump of at most ref_blend_max_deg decays over this time constant "
          "(0: taken at once)", 0.0, 10.0, read_only=True),
    Param("ref_blend_max_deg", 3.0, "deg", "larger reference jumps are commanded steps, taken at once", 0.0, 180.0,
          read_only=True),
    Param("ref_blend_rate_degps", 1e6, "deg/s", "a blended jump decays no faster than this (alloc: 0.09 units per "
          "10 ms step at 8 deg/s)", 1e-3, 1e6, read_only=True),
    Param("ref_extrapolate_s", 0.1, "s", "carry the reference forward with its yaw_rate_radps for at most this long "
          "after its stamp (0: hold it)", 0.0, 10.0),
    # off by default: the odometry's yaw rate is one IMU sample's (2-5 deg/s of sample-to-sample
    # scatter in the mission), which 50 ms of extrapolation turns into +-0.15 deg of heading noise
    # (measured with the timer, whose phase added up to a period of age). Event-driven, the age
    # is the transport and fusion latency only: 0.1 s gave better mission figures at 0.5x, but one
    # loaded 1x test_mission run with it lost tracking (undiagnosed), so it stays off (controllers.md)
    Param("meas_extrapolate_s", 0.0, "s", "carry the measured heading to the control instant with the odometry's "
          "yaw rate, for at most this long after its stamp (0: use it as received)", 0.0, 1.0),
    # the watchdog's prediction through a gap of the heading (issue 16/18; core/predict.py): the plant
    # model through gaps up to 0.15 s (predict_model: true, predict_max_s 0.15, predict_after_s 0.015,
    # blend rates 4 and 8 deg/s). The 0.5x mission met p99.9 <= 0.2 on every step with it (3/3);
    # opt-in for a session after two test_two_hosts failures, which were the fusion's odom attitude
    # pull (fixed in da8fbf5) and, in ctrl5's re-test, a fusion output > 0.2 s behind under load:
    # the same with the previous settings (3 of 7 runs failed; these 6 of 17). Through 50-100 ms gaps
    # at 1x under load the previous constant-rate 50 ms prediction stepped the commands (30 jumps
    # > 0.5 in a run at load 11-14 counting steps within 0.3 s of gaps up to 0.1 s; these: 1-2):
    # so these are the defaults again (controllers.md). predict_model false: the constant-rate
    # prediction, at most 0.05 s (0.15 s of it made a ringing loop ring on: 34 jumps at load 10)
    Param("predict_max_s", 0.05, "s", "event-driven: while no heading arrives, step on the last one carried "
          "(predict_model) for at most this long after its stamp (0: hold the last command until stale)", 0.0, 10.0,
          read_only=True),
    # 15 ms: the next heading half a period late; with the model the prediction is as good as a sample
    # over a period (the constant-rate one was started only 1.5 periods late, at 25 ms). The watchdog
    # steps whole elapsed periods only (core/trigger.periods_elapsed), never into the future
    Param("predict_after_s", 0.025, "s", "event-driven: a heading this overdue (since the last step) starts the "
          "prediction", 0.0, 10.0, read_only=True),
    Param("predict_model", False, "", "carry the heading through a gap with the ch.7 plant model driven by the "
          "commands published (false: with the odometry's yaw rate)", read_only=True),
    Param("predict_blend_s", 0.1, "s", "the prediction error found when the late heading arrives decays with this "
          "time constant (0: taken at once)", 0.0, 10.0, read_only=True),
    Param("predict_blend_rate_degps", 1e6, "deg/s", "... but never faster than this (alloc: 0.046 units per 10 ms "
          "step at 4 deg/s)", 1e-3, 1e6, read_only=True),
    Param("predict_blend_max_deg", 3.0, "deg", "larger prediction errors are taken at once", 0.0, 180.0,
          read_only=True),
    Param("diag_odom_hz", 0.0, "Hz", "expected odometry/local rate (0: only staleness is checked)", 0.0, 10000.0,
          read_only=True),
    Param("diag_rate_tolerance", 0.3, "", "relative band around the expected rate before WARN", 0.0, 0.99,
          read_only=True),
    Param("diag_saturated_warn", 0.2, "", "share of the last second's steps saturated above which WARN", 0.0, 1.0,
          read_only=True),
    Param("diag_stale_warn", 0.2, "", "share of the last second's steps in HOLD_STALE above which WARN", 0.0, 1.0,
          read_only=True),
]

_DESIGN_KEYS = [k for k in DEFAULTS]


class HeadingCtrlNode(Node):
    def __init__(self) -> None:
        super().__init__("heading_ctrl")
        p = declare_all(self, PARAMS)
        if p["controller"] not in CONTROLLERS:
            raise ValueError(f"parameter 'controller': unknown controller '{p['controller']}' "
                             f"(available: {', '.join(CONTROLLERS)})")
        self.dt_s = 1.0 / p["rate_hz"]
        if p["compute_on"] not in ("odometry", "timer"):
            raise ValueError(f"parameter 'compute_on' must be 'odometry' or 'timer', got '{p['compute_on']}'")
        self.event_driven = p["compute_on"] == "odometry"
        self.dt_ns = int(round(self.dt_s * 1e9))
        self._step_stamp_ns: int | None = None  # stamp of the last heading stepped (event-driven)
        self._last_inputs: tuple[float, float] | None = None  # (ref_deg, meas_deg) of the last step
        self.blend = ReferenceBlend(p["ref_blend_s"], math.radians(p["ref_blend_max_deg"]),
                                    math.radians(p["ref_blend_rate_degps"]))
        design = designs.build(p["controller"], **{k: p[k] for k in _DESIGN_KEYS})
        dmax = check_stability(design, p["rate_hz"], p["assumed_delay_steps"])
        self.bank = design.make(self.dt_s, p["actuator_limit"])
        extra = "".join(f", {k} {v}" for k, v in design.info.items())
        self.get_logger().info(
            f"{p['controller']} at {p['rate_hz']:g} Hz: loop of the four wheels stable for dt < {dmax * 1e3:.2f} ms "
            f"({p['assumed_delay_steps']} step delay), limit {p['actuator_limit']:g}{extra}")
        self.controller = p["controller"]
        self.q_heading = p["quantize_heading_deg"]
        self.q_cmd = p["quantize_command"]
        self.stale_ns = int(p["stale_timeout_s"] * 1e9)
        self.hold_ns = int(p["stale_hold_last_s"] * 1e9)
        self._u_last = np.zeros(4)
        self._yaw: float | None = None
        self._yaw_unwrapped = 0.0
        self._yaw_ns = 0
        self._yaw_seen = False  # a heading received (its stamp in _yaw_ns)
        self._yaw_rate = 0.0
        self.meas_extrap_ns = int(p["meas_extrapolate_s"] * 1e9)
        # the model the prediction carries the heading with through a gap: the commands as published
        self.cmd_model = CommandModel(limit=p["actuator_limit"]) if p["predict_model"] else None
        self.pred = HeadingPredictor(p["predict_blend_s"], math.radians(p["predict_blend_max_deg"]), self.cmd_model,
                                     math.radians(p["predict_blend_rate_degps"]))
        self.predict_max_ns = int(p["predict_max_s"] * 1e9)
        self.predict_after_ns = int(p["predict_after_s"] * 1e9)
        if self.event_driven and self.predict_max_ns >= self.stale_ns:
            raise ValueError(f"parameter 'predict_max_s' ({p['predict_max_s']:g} s) must be below "
                             f"'stale_timeout_s' ({p['stale_timeout_s']:g} s)")
        self._ref: float | None = None
        self._ref_rate = 0.0
        self._ref_ns = 0
        self.ref_extrap_ns = int(p["ref_extrapolate_s"] * 1e9)
        self._ref_frame = ""
        self._meas_frame = ""
        self.map_frame = p["map_frame"]
        self._map_yaw: dict[str, float] = {}  # child frame -> yaw of map -> child (from /tf)
        self._tf_sub = None
        self._active = False
        self._fallbacks_logged = 0
        self.add_on_set_parameters_callback(self._on_set)
        self.pub = self.create_publisher(WheelCommands, C.WHEEL_CMD.rel, profile(C.WHEEL_CMD))
        # best effort matches reliable and best-effort publishers (fusion output or simulator truth)
        # taken as CDR bytes, only the stamp, frames, orientation and yaw rate read (codec.odometry_heading_from_cdr)
        self.create_subscription(Odometry, C.ODOM_LOCAL.rel, self._on_odom_cdr, qos_profile_sensor_data, raw=True)
        subscribe_latched(self, HeadingReference, C.HEADING_REF, self._on_ref)
        self.create_timer(self.dt_s, self._tick)
        # /diagnostics: inputs, and the shares of the last second's control steps
        self.diag = Updater(self)
        self.rate_odom = self.diag.rate(C.ODOM_LOCAL.name, p["diag_odom_hz"], tolerance=p["diag_rate_tolerance"],
                                        stale_s=max(1.0, p["stale_timeout_s"]))
        self.rate_ref = self.diag.rate(C.HEADING_REF.name, 0.0, stale_s=1e9)  # latched: presence only
        n = max(1, int(round(p["rate_hz"])))
        self.share_sat, self.share_stale, self.share_invalid = H.ShareMonitor(n), H.ShareMonitor(n), H.ShareMonitor(n)
        self.share_pred = H.ShareMonitor(n)
        self.diag_sat, self.diag_stale = p["diag_saturated_warn"], p["diag_stale_warn"]
        self.diag.add("control", self._diag_control)
        if hasattr(self.bank, "fallbacks"):
            self.create_timer(1.0, self.log_fallbacks)

    def log_fallbacks(self) -> None:
        """mpc: the count of fallback commands, when it grew."""
        n = self.bank.fallbacks
        if n != self._fallbacks_logged:
            self._fallbacks_logged = n
            self.get_logger().warn(f"mpc: {n} fallback(s) to alloc in {self.bank.steps} steps",
                                   throttle_duration_sec=10.0)

    def _on_set(self, params):
        from rcl_interfaces.msg import SetParametersResult
        for prm in params:
            if prm.name == "stale_timeout_s":
                self.stale_ns = int(prm.value * 1e9)
            elif prm.name == "stale_hold_last_s":
                self.hold_ns = int(prm.value * 1e9)
            elif prm.name == "ref_extrapolate_s":
                self.ref_extrap_ns = int(prm.value * 1e9)
            elif prm.name == "meas_extrapolate_s":
                self.meas_extrap_ns = int(prm.value * 1e9)
        return SetParametersResult(successful=True)

    def _on_odom_cdr(self, raw: bytes) -> None:
        """``odometry/local`` as CDR bytes (:func:`mwcv_msgs_py.codec.odometry_heading_from_cdr`; a big-endian message by
        rclpy's deserialiser): what :meth:`_on_odom` reads, without building the message."""
        if raw[1] != 1:
            self._on_odom(deserialize_message(raw, Odometry))
            return
        t_ns, frame, q, wz = odometry_heading_from_cdr(raw)
        self._on_heading(t_ns, frame, xyzw_to_yaw(*q), wz)

    def _on_odom(self, msg: Odometry) -> None:
        q = msg.pose.pose.orientation
        self._on_heading(stamp_to_ns(msg.header.stamp), msg.header.frame_id, quaternion_to_yaw(q),
                         msg.twist.twist.angular.z)

    def _on_heading(self, stamp_ns: int, frame_id: str, yaw: float, wz: float) -> None:
        """A heading sample: ``yaw`` [rad] in ``frame_id`` stamped ``stamp_ns``, yaw rate ``wz``
        (base_link z: the yaw rate of a vehicle on level ground)."""
        self.rate_odom.tick(self.diag.now_ns())
        self._meas_frame = frame_id
        if math.isfinite(yaw) and self._yaw is not None and math.isfinite(self._yaw):
            self._yaw_unwrapped += wrap_pi(yaw - self._yaw)  # continuous heading for the D term
        else:
            self._yaw_unwrapped = yaw
        self._yaw = yaw
        prev_ns = self._yaw_ns if self._yaw_seen else None
        self._yaw_ns = stamp_ns
        self._yaw_seen = True
        self._yaw_rate = wz if math.isfinite(wz) else 0.0
        if math.isfinite(yaw):
            self.pred.add(self._yaw_ns, self._yaw_unwrapped, self._yaw_rate,
                          self._step_stamp_ns if self.event_driven else None)
        else:
            self.pred.reset()
        if self.event_driven:
            if stale_gap(self._yaw_ns, prev_ns, self.stale_ns):
                # a gap the watchdog would have held as stale (it did not run: the node itself
                # stalled): restart bumplessly from the command published last, as after a hold
                self._active = False
            n = steps_due(self._yaw_ns, self._step_stamp_ns, self.dt_ns, max(1, self.stale_ns // self.dt_ns))
            if n:
                self._step_stamp_ns = self._yaw_ns
                # the control instant is the heading's stamp (reference and heading at the same
                # time: the reference at the arrival time moved the error by the reference's
                # motion over the input delay), or meas_extrapolate_s later at most
                now = self.get_clock().now().nanoseconds
                self._control(n, self._yaw_ns + min(max(now - self._yaw_ns, 0), self.meas_extrap_ns))

    def _on_ref(self, msg: HeadingReference) -> None:
        self.rate_ref.tick(self.diag.now_ns())
        now = self.get_clock().now().nanoseconds
        same_frame = self._ref is not None and msg.header.frame_id == self._ref_frame
        before = self._ref_own_frame(now) if same_frame else None
        self._ref = msg.heading_rad
        self._ref_rate = msg.yaw_rate_radps if math.isfinite(msg.yaw_rate_radps) else 0.0
        self._ref_ns = stamp_to_ns(msg.header.stamp)
        self._ref_frame = msg.header.frame_id
        if math.isfinite(self._ref):
            self.blend.on_new(before, self._ref_own_frame(now, blended=False), now)
        if self._ref_frame == self.map_frame and self._tf_sub is None:
            from tf2_msgs.msg import TFMessage
            self._tf_sub = self.create_subscription(TFMessage, C.TF.name, self._on_tf, profile(C.TF))

    def _on_tf(self, msg) -> None:
        for t in msg.transforms:
            if t.header.frame_id == self.map_frame:
                self._map_yaw[t.child_frame_id] = quaternion_to_yaw(t.transform.rotation)

    def _ref_own_frame(self, now_ns: int, blended: bool = True) -> float:
        """The reference at ``now_ns`` in its own frame: carried forward with its rate, plus the
        decaying offset of a blended jump."""
        ref = self._ref
        if self._ref_rate and self.ref_extrap_ns and self._ref_ns:
            # first-order hold: the reference's own rate since its stamp, at most ref_extrapolate_s
            age = min(max(now_ns - self._ref_ns, 0), self.ref_extrap_ns)
            ref = ref + self._ref_rate * age * 1e-9
        return ref + self.blend.offset(now_ns) if blended else ref

    def _ref_in_meas_frame(self, t_ns: int | None = None) -> float | None:
        """The reference at ``t_ns`` (default now) as a yaw in the measurement's frame; None while
        the transform is unknown."""
        rf, mf = self._ref_frame, self._meas_frame
        ref = self._ref_own_frame(self.get_clock().now().nanoseconds if t_ns is None else t_ns)
        if not rf or rf == mf or rf != self.map_frame:
            return ref
        yaw = self._map_yaw.get(mf)
        return None if yaw is None else ref - yaw

    def _tick(self) -> None:
        """Timer: the control step (``compute_on: timer``) or the watchdog, which publishes the safe
        command while the heading is stale or missing, the reference missing or invalid."""
        if self.event_driven:
            now = self.get_clock().now().nanoseconds
            fresh = (self._yaw is not None and self._ref is not None and now - self._yaw_ns <= self.stale_ns
                     and math.isfinite(self._yaw) and math.isfinite(self._ref))
            if fresh:
                # the heading is overdue: step on its prediction (the loop keeps its rate through a
                # gap of the fusion's output instead of holding the command and then stepping over
                # the whole gap at once), at most predict_max_s after the last heading's stamp
                last = self._step_stamp_ns
                if (self.predict_max_ns and self._active and last is not None
                        and self.predict_after_ns <= now - self._yaw_ns <= self.predict_max_ns):
                    n = periods_elapsed(now, last, self.dt_ns, max(1, self.stale_ns // self.dt_ns))
                    if n:
                        self._step_stamp_ns = last + n * self.dt_ns
                        self._control(n, self._step_stamp_ns, predicted=True)
                return  # otherwise the next heading computes the command
        self._control(1)

    def _inputs(self, ref: float, t_ns: int, predicted: bool) -> tuple[float, float]:
        """(reference, heading) [deg] for the control instant ``t_ns``; thesis units, the reference
        taken on the circle nearest the heading. The heading: event-driven, the sample at its stamp
        or the watchdog's prediction through a gap (core/predict.py); with the timer, carried to now
        for at most ``meas_extrapolate_s`` (on a loaded machine the odometry arrives in bursts
        50-100 ms apart, and each burst kicked the D term)."""
        horizon = self.predict_max_ns if predicted else self.meas_extrap_ns
        meas = self.pred.at(t_ns, max(horizon, self.meas_extrap_ns))
        meas_deg = math.degrees(meas)
        ref_deg = meas_deg + math.degrees(wrap_pi(ref - (self._yaw + meas - self._yaw_unwrapped)))
        if self.q_heading:
            meas_deg = round(meas_deg / self.q_heading) * self.q_heading
        return ref_deg, meas_deg

    def _control(self, n_steps: int, t_ns: int | None = None, predicted: bool = False) -> None:
        """Compute and publish one command for the control instant ``t_ns`` (default now: the timer);
        ``n_steps`` > 1: the controller first steps ``n_steps - 1`` times on the previous inputs
        (headings missed since the last step). ``predicted``: the watchdog's step through a gap."""
        now = self.get_clock().now().nanoseconds
        t_eval = now if t_ns is None else t_ns
        controller = self.controller
        u = np.zeros(4)
        ref = self._ref_in_meas_frame(t_eval) if self._ref is not None else None
        no_tf = self._ref is not None and ref is None
        if self._yaw is not None and not (math.isfinite(self._yaw) and (self._ref is None or math.isfinite(self._ref))):
            status = WheelCommands.STATUS_INVALID_INPUT
            self._active = False
            self.get_logger().warn("non-finite heading or reference: zero command", throttle_duration_sec=2.0)
        elif self._yaw is None or ref is None or now - self._yaw_ns > self.stale_ns:
            if no_tf:
                self.get_logger().warn(f"reference in '{self._ref_frame}', measurement in '{self._meas_frame}': "
                                       "waiting for that transform on /tf", throttle_duration_sec=2.0)
            status = WheelCommands.STATUS_HOLD_STALE
            if self.hold_ns and self._yaw is not None and now - self._yaw_ns <= self.stale_ns + self.hold_ns:
                u = self._u_last  # within the hold: the last command, controller frozen
            if self._active:
                self.get_logger().warn(f"heading input stale: holding {'the last' if self.hold_ns else 'zero'} command",
                                       throttle_duration_sec=2.0)
            self._active = False
        else:
            ref_deg, meas_deg = self._inputs(ref, t_eval, predicted)
            if not self._active:  # (re)start bumplessly from the command held so far
                self.bank.reset_bumpless(self._u_last, ref_deg, meas_deg)
                self._active = True
            elif n_steps > 1 and (predicted or self.cmd_model is not None):
                # the watchdog's periods since its last step, each on its own predicted inputs; with
                # the model also the periods of headings missed before this one (carried back from
                # it: the held inputs made the first command after a lost output step by two
                # periods' worth at once)
                for k in range(n_steps - 1, 0, -1):
                    t_k = t_eval - k * self.dt_ns
                    r_k = self._ref_in_meas_frame(t_k)
                    self.bank.step(*self._inputs(ref if r_k is None else r_k, t_k, True))
            elif n_steps > 1 and self._last_inputs is not None:
                # the elapsed periods without a heading, on the inputs held (what the timer did)
                for _ in range(n_steps - 1):
                    self.bank.step(*self._last_inputs)
            self._last_inputs = (ref_deg, meas_deg)
            u = self.bank.step(ref_deg, meas_deg)
            if self.q_cmd:  # rounding must not carry a command past the limit
                u = np.clip(np.round(u / self.q_cmd) * self.q_cmd, -self.bank.limit, self.bank.limit)
            status = WheelCommands.STATUS_SATURATED if self.bank.saturated else WheelCommands.STATUS_OK
            if getattr(self.bank, "used_fallback", False):
                controller = f"{self.controller}:fallback"
        self._u_last = u
        # published first, the bookkeeping after (issue 18 aim 3: the model's update and the
        # diagnostics' shares took 0.1-0.3 ms of the heading -> command path, measured in-process)
        t_pub = self.get_clock().now().nanoseconds
        # its CDR bytes (codec.wheel_cmd_cdr: rclpy's serialisation byte for byte, without the message)
        self.pub.publish(wheel_cmd_cdr(now, C.FRAME_BASE, u, status, controller))
        if self.cmd_model is not None:  # from its publish instant on the plant applies it
            self.cmd_model.command(t_pub, u)
        self.share_sat.add(status == WheelCommands.STATUS_SATURATED)
        self.share_stale.add(status == WheelCommands.STATUS_HOLD_STALE)
        self.share_invalid.add(status == WheelCommands.STATUS_INVALID_INPUT)
        self.share_pred.add(predicted and status in (WheelCommands.STATUS_OK, WheelCommands.STATUS_SATURATED))

    def _diag_control(self, st: H.Status, _now_ns: int) -> None:
        sat, stale, bad = self.share_sat.share, self.share_stale.share, self.share_invalid.share
        st.add("controller", self.controller)
        st.add("saturated_share", sat)
        st.add("hold_stale_share", stale)
        st.add("invalid_input_share", bad)
        st.add("predicted_share", self.share_pred.share)  # watchdog steps on a predicted heading (gaps)
        st.add("predictions_blended", self.pred.blended)
        if hasattr(self.bank, "fallbacks"):  # mpc: steps that used the alloc fallback command
            st.add("mpc_fallbacks", f"{self.bank.fallbacks} of {self.bank.steps}")
        if bad > 0.0:
            st.merge(H.ERROR, f"non-finite heading or reference in {100 * bad:.0f} % of the last second's steps")
        if stale > self.diag_stale:
            why = ("no reference yet" if self._ref is None else "no heading yet" if self._yaw is None else
                   "no transform for the reference's frame" if self._ref_in_meas_frame() is None else "heading stale")
            st.merge(H.WARN, f"holding a safe command in {100 * stale:.0f} % of the last second ({why})")
        if sat > self.diag_sat:
            st.merge(H.WARN, f"saturated in {100 * sat:.0f} % of the last second's steps "
                             f"(limit {self.bank.limit:g}): the reference asks more than the wheels give")
        if st.level == H.OK:
            st.message = f"tracking ({self.controller})"


def main(args=None) -> int:
    return run(HeadingCtrlNode, args)
