"""The fusion node's /tf as direct CDR bytes (codec.tf_message_cdr, issue 18): the same bytes
as rosbags' serialisation of the same TFMessage (which zeroes the padding; rclpy's leaves
whatever was in its buffer there), and rclpy reads them back as the message the node built
before (rclpy TransformStamped objects), for any frame names (every alignment), stamps and
values."""
from __future__ import annotations

from hypothesis import given, settings, strategies as st
from rclpy.serialization import deserialize_message
from geometry_msgs.msg import TransformStamped
from tf2_msgs.msg import TFMessage

from mwcv_msgs_py.codec import tf_message_cdr
from mwcv_msgs_py import codec
from mwcv_msgs_py.bag import typestore

TS = typestore()

_frames = st.text(alphabet="abcdefgh_/0123456789", min_size=0, max_size=13)
_finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
_stamps = st.integers(min_value=0, max_value=2**31 * 10**9 - 1)
_tf = st.tuples(_frames, _frames, st.lists(_finite, min_size=3, max_size=3),
                st.lists(_finite, min_size=4, max_size=4))


def _rclpy_tf(stamp_ns, tfs) -> TFMessage:
    out = []
    for parent, child, p, q in tfs:
        m = TransformStamped()
        m.header.stamp = codec.stamp(codec.rclpy_types, stamp_ns)
        m.header.frame_id, m.child_frame_id = parent, child
        tr, rot = m.transform.translation, m.transform.rotation
        tr.x, tr.y, tr.z = p
        rot.x, rot.y, rot.z, rot.w = q
        out.append(m)
    return TFMessage(transforms=out)


def _rosbags_tf(stamp_ns, tfs) -> bytes:
    T = codec.bag_types
    msg = T("tf2_msgs/msg/TFMessage")(transforms=[T("geometry_msgs/msg/TransformStamped")(
        header=codec.header(T, stamp_ns, parent), child_frame_id=child,
        transform=T("geometry_msgs/msg/Transform")(translation=codec.vector3(T, p), rotation=codec.quaternion(T, q)))
        for parent, child, p, q in tfs])
    return bytes(TS.serialize_cdr(msg, "tf2_msgs/msg/TFMessage"))


@settings(max_examples=80, deadline=None)
@given(_stamps, st.lists(_tf, min_size=0, max_size=3))
def test_tf_message_cdr_is_the_serialisation_of_the_message(stamp_ns, tfs):
    raw = tf_message_cdr(stamp_ns, tfs)
    assert raw == _rosbags_tf(stamp_ns, tfs)
    assert deserialize_message(raw, TFMessage) == _rclpy_tf(stamp_ns, tfs)
