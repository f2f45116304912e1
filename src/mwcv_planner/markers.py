"""The planner's scene as ``visualization_msgs/MarkerArray`` (``planner/markers``, for Foxglove's
3D panel or RViz): the obstacles, the plan and the goal, in ``map``.

* each obstacle (Gaussian repulsor x, y, sigma, c) is a translucent cylinder of radius sigma
  (the field is exp(-d^2 / (2 sigma^2)) of its peak there) and height c [m] (its weight);
* the plan is a line strip through its poses, the goal an arrow at its pose;
* the first marker is DELETEALL, so an obstacle or plan that is gone disappears too.
"""
from __future__ import annotations

import numpy as np
from geometry_msgs.msg import Point
from visualization_msgs.msg import Marker, MarkerArray

from mwcv_msgs_py import contract as C


def _marker(stamp, ns: str, mid: int, kind: int, rgba) -> Marker:
    m = Marker()
    m.header.stamp = stamp
    m.header.frame_id = C.FRAME_MAP
    m.ns, m.id, m.type, m.action = ns, mid, kind, Marker.ADD
    m.color.r, m.color.g, m.color.b, m.color.a = (float(v) for v in rgba)
    m.pose.orientation.w = 1.0
    return m


def planner_markers(obstacles: np.ndarray, path, stamp) -> MarkerArray:
    """``obstacles``: (n, 4) x, y, sigma, c; ``path``: the last nav_msgs/Path or None."""
    clear = Marker()
    clear.header.stamp, clear.header.frame_id, clear.action = stamp, C.FRAME_MAP, Marker.DELETEALL
    out = [clear]
    for i, (x, y, sigma, c) in enumerate(np.asarray(obstacles, dtype=float).reshape(-1, 4)):
        m = _marker(stamp, "obstacles", i, Marker.CYLINDER, (0.9, 0.2, 0.1, 0.5))
        h = max(float(c), 0.05)
        m.pose.position.x, m.pose.position.y, m.pose.position.z = float(x), float(y), h / 2
        m.scale.x = m.scale.y = 2.0 * float(sigma)
        m.scale.z = h
        out.append(m)
    if path is not None and path.poses:
        line = _marker(stamp, "plan", 0, Marker.LINE_STRIP, (0.1, 0.8, 0.2, 1.0))
        line.scale.x = 0.15
        line.points = [Point(x=p.pose.position.x, y=p.pose.position.y, z=0.05) for p in path.poses]
        goal = _marker(stamp, "goal", 0, Marker.ARROW, (0.2, 0.4, 1.0, 1.0))
        goal.pose = path.poses[-1].pose
        goal.scale.x, goal.scale.y, goal.scale.z = 2.0, 0.3, 0.3
        out += [line, goal]
    return MarkerArray(markers=out)
