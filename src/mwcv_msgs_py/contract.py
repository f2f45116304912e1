"""The interface contract of the MWCV node graph: topic names, message types, QoS and frames.

This module is the single place where topic strings, type names and frame ids are spelled.
Nodes, tools (bag import/replay/record) and tests import it instead of repeating literals.
It is pure Python (no rclpy import) so that the bag tools and cores can use it too;
:mod:`mwcv_msgs_py.qos` turns the QoS classes below into rclpy profiles.

Conventions (REP-103/105/145):

* SI units, angles in radians, ENU local frames, FLU body frame.
* Frames: ``earth`` (ECEF), ``map`` (ENU at a datum), ``odom``, ``base_link``; sensors
  ``imu_link`` and ``gps_link`` are fixed to ``base_link``. The fusion publishes the tree
  ``map -> odom -> base_link`` on /tf and ``base_link -> imu_link|gps_link`` on /tf_static
  (REP-105: ``odom -> base_link`` continuous, ``map -> odom`` takes the GNSS corrections; see
  :mod:`mwcv_localization.core.frames`); the plant's truth lives under ``truth/...``.
* Heading = yaw about +z (up) of ``map``, counter-clockwise from east.
* ``/imu/data`` carries specific force *including* gravity (+9.81 m/s^2 on z at rest).
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import Enum


class QosClass(str, Enum):
    """How a topic is delivered. See :func:`mwcv_msgs_py.qos.profile`."""

    SENSOR = "sensor"  # BEST_EFFORT, KEEP_LAST 5, VOLATILE (rclpy qos_profile_sensor_data)
    RELIABLE = "reliable"  # RELIABLE, KEEP_LAST 10, VOLATILE
    LATCHED = "latched"  # RELIABLE, KEEP_LAST 1, TRANSIENT_LOCAL (late joiners get the last one)
    CLOCK = "clock"  # BEST_EFFORT, KEEP_LAST 1 (what rclpy's /clock subscriber expects)
    TF = "tf"  # RELIABLE, KEEP_LAST 100, VOLATILE (what tf2's TransformListener subscribes with)


@dataclass(frozen=True)
class Topic:
    """One entry of the contract."""

    name: str
    type: str  # ROS type name, e.g. "sensor_msgs/msg/Imu"
    qos: QosClass
    frame_id: str  # header.frame_id the publisher writes ("" when there is no header)
    publisher: str  # the node that publishes it
    description: str

    @property
    def rel(self) -> str:
        """The name nodes use: relative (so a node namespace applies), except global /clock."""
        return self.name if self.name == "/clock" else self.name.lstrip("/")


# Frames (REP-105)
FRAME_EARTH = "earth"
FRAME_MAP = "map"
FRAME_ODOM = "odom"
FRAME_BASE = "base_link"
FRAME_IMU = "imu_link"
FRAME_GPS = "gps_link"
# the simulator's truth, its own frames so nothing collides with the estimate's tree
TRUTH_PREFIX = "truth/"
FRAME_TRUTH_BASE = TRUTH_PREFIX + FRAME_BASE

# Wheel order used everywhere a 4-vector of commands appears.
WHEELS = ("r1", "r2", "l1", "l2")

CLOCK = Topic("/clock", "rosgraph_msgs/msg/Clock", QosClass.CLOCK, "", "plant",
              "Simulated time, when the plant drives the clock (use_sim_time)")
IMU = Topic("/imu/data", "sensor_msgs/msg/Imu", QosClass.SENSOR, FRAME_IMU, "plant",
            "IMU: angular velocity [rad/s] and specific force incl. gravity [m/s^2], FLU")
COMPASS = Topic("/compass/heading", "mwcv_msgs/msg/HeadingReference", QosClass.SENSOR, FRAME_BASE,
                "plant", "Compass (CMPS11-like) heading as ENU yaw [rad]")
GPS_FIX = Topic("/gps/fix", "sensor_msgs/msg/NavSatFix", QosClass.SENSOR, FRAME_GPS, "plant",
                "GNSS receiver fix: deg, ellipsoidal altitude, ENU covariance [m^2]")
GPS_VEL = Topic("/gps/vel", "geometry_msgs/msg/TwistWithCovarianceStamped", QosClass.SENSOR,
                FRAME_GPS, "plant", "GNSS velocity, ENU [m/s] (linear part only)")
GNSS_RAW = Topic("/gnss/raw", "mwcv_msgs/msg/GnssRawEpoch", QosClass.SENSOR, FRAME_GPS, "plant",
                 "Raw pseudoranges and rates per satellite, with satellite states")
GROUND_TRUTH = Topic("/ground_truth/odom", "nav_msgs/msg/Odometry", QosClass.SENSOR, FRAME_MAP,
                     "plant", "Simulator truth: pose in map (ENU), twist in truth/base_link (child frame)")
REFERENCE_FIX = Topic("/reference/fix", "sensor_msgs/msg/NavSatFix", QosClass.SENSOR, FRAME_GPS,
                      "importer", "Reference trajectory of a real recording (never fused)")
ODOM_FILTERED = Topic("/odometry/filtered", "nav_msgs/msg/Odometry", QosClass.RELIABLE, FRAME_MAP,
                      "fusion", "Fused pose in map (ENU at the datum), twist in base_link")
ODOM_LOCAL = Topic("/odometry/local", "nav_msgs/msg/Odometry", QosClass.RELIABLE, FRAME_ODOM,
                   "fusion", "Continuous pose in odom (never jumps; for control loops), twist in base_link")
GPS_FILTERED = Topic("/gps/filtered", "sensor_msgs/msg/NavSatFix", QosClass.RELIABLE, FRAME_BASE,
                     "fusion", "Fused base_link position as a NavSatFix (frame base_link, as navsat_transform)")
TF = Topic("/tf", "tf2_msgs/msg/TFMessage", QosClass.TF, "", "fusion",
           "map -> odom (GNSS corrections) and odom -> base_link (continuous), at every output")
TF_STATIC = Topic("/tf_static", "tf2_msgs/msg/TFMessage", QosClass.LATCHED, "", "fusion",
                  "base_link -> imu_link (mounting) and base_link -> gps_link (lever arm)")
SET_POSE = Topic("/set_pose", "geometry_msgs/msg/PoseWithCovarianceStamped", QosClass.RELIABLE, FRAME_MAP,
                 "user", "Re-initialise the fusion at this pose (map), as robot_localization's set_pose")
DIAGNOSTICS = Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", QosClass.RELIABLE, "",
                    "every node", "Health at 1 Hz: input rates, filter, controller, planner, plant (OK/WARN/ERROR)")
LOC_STATUS = Topic("/localization/status", "mwcv_msgs/msg/LocalizationStatus", QosClass.RELIABLE,
                   "", "fusion", "Fusion mode, satellites, innovation statistics, health")
GOAL = Topic("/goal_pose", "geometry_msgs/msg/PoseStamped", QosClass.LATCHED, FRAME_MAP,
             "user", "Goal pose for the planner (latched or volatile, e.g. RViz: both are received)")
OBSTACLES = Topic("/obstacles", "mwcv_msgs/msg/ObstacleArray", QosClass.LATCHED, FRAME_MAP,
                  "user", "Gaussian repulsors for the planner (latched or volatile publishers)")
PLAN = Topic("/plan", "nav_msgs/msg/Path", QosClass.LATCHED, FRAME_MAP, "planner",
             "Planned path with stamps")
PLANNER_STATUS = Topic("/planner/status", "diagnostic_msgs/msg/DiagnosticStatus", QosClass.LATCHED, "",
                       "planner", "Planning result: level OK/ERROR, reason, method, J, solve time, goal reached")
PLANNER_MARKERS = Topic("/planner/markers", "visualization_msgs/msg/MarkerArray", QosClass.LATCHED, FRAME_MAP,
                        "planner", "The planner's obstacles (1-sigma cylinders), plan and goal, for the 3D view")
HEADING_REF = Topic("/heading_ref", "mwcv_msgs/msg/HeadingReference", QosClass.LATCHED,
                    FRAME_ODOM, "planner / user",
                    "Heading reference (yaw in its header frame: odom from the follower, map accepted) "
                    "for the wheel controllers (latched or volatile publishers)")
WHEEL_CMD = Topic("/wheel_cmd", "mwcv_msgs/msg/WheelCommands", QosClass.RELIABLE, FRAME_BASE,
                  "heading_ctrl", "Steering commands R1 R2 L1 L2 (plant input unit)")
CMD_VEL = Topic("/cmd_vel", "geometry_msgs/msg/TwistStamped", QosClass.RELIABLE, FRAME_BASE, "planner",
                "Forward speed command, linear.x [m/s] (0 = stop; the plant brakes when it goes stale)")
VEHICLE_SPEED = Topic("/vehicle/speed", "geometry_msgs/msg/TwistWithCovarianceStamped", QosClass.SENSOR,
                      FRAME_BASE, "plant / importer",
                      "Wheel odometer: forward speed linear.x [m/s] (variance 0 = unknown; other axes -1 = not measured)")

ALL_TOPICS: tuple[Topic, ...] = (
    CLOCK, IMU, COMPASS, GPS_FIX, GPS_VEL, GNSS_RAW, GROUND_TRUTH, REFERENCE_FIX,
    ODOM_FILTERED, ODOM_LOCAL, GPS_FILTERED, TF, TF_STATIC, LOC_STATUS, SET_POSE, GOAL, OBSTACLES, PLAN,
    PLANNER_STATUS, PLANNER_MARKERS, HEADING_REF, WHEEL_CMD, CMD_VEL, VEHICLE_SPEED, DIAGNOSTICS,
)

BY_NAME = {t.name: t for t in ALL_TOPICS}


def markdown_table() -> str:
    """The contract as a Markdown table (the README's copy is checked against this)."""
    rows = ["| topic | type | QoS | frame_id | publisher | content |", "|---|---|---|---|---|---|"]
    for t in ALL_TOPICS:
        rows.append(f"| `{t.name}` | `{t.type}` | {t.qos.value} | {t.frame_id or '-'} | "
                    f"{t.publisher} | {t.description} |")
    return "\n".join(rows)
