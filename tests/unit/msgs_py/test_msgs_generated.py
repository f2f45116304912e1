"""The generated mwcv_msgs interfaces: importable, faithful to the .msg files, serializable.

Needs the interfaces installed into the venv by ``python -m mwcv_msgs_py.build_interfaces``.
The .msg files are parsed independently by rosbags, which is also the reference for the
RIHS01 type hashes and for CDR (de)serialization.
"""

from __future__ import annotations

import importlib
import json
import math
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from mwcv_bringup.testing import next_domain_id

from mwcv_msgs_py import build_interfaces

PKG_SRC = build_interfaces.PKG_SRC
MSG_FILES = sorted((PKG_SRC / 'msg').glob('*.msg'))
MSG_NAMES = [p.stem for p in MSG_FILES]
PREFIX = Path(sys.prefix)

BUILD_HINT = 'run: .venv/bin/python -m mwcv_msgs_py.build_interfaces'

try:
    import mwcv_msgs.msg as mwcv_msg_mod
except ImportError as exc:  # pragma: no cover - only when not built
    pytest.fail(f'mwcv_msgs is not importable ({exc}); {BUILD_HINT}', pytrace=False)

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from rosbags.typesys import Stores, get_typestore, get_types_from_msg  # noqa: E402
from rosbags.typesys.base import Nodetype  # noqa: E402


# --------------------------------------------------------------------------- helpers
@pytest.fixture(scope='module')
def typestore():
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for path in MSG_FILES:
        types.update(get_types_from_msg(path.read_text(), f'mwcv_msgs/msg/{path.stem}'))
    store.register(types)
    return store


def rosbags_def(typestore, name: str):
    return typestore.fielddefs[f'mwcv_msgs/msg/{name}']


def msg_class(rclpy_type: str):
    """'std_msgs/Header' -> class."""
    pkg, name = rclpy_type.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


_BASE_TO_RCLPY = {'float64': 'double', 'float32': 'float', 'bool': 'boolean', 'byte': 'octet',
                  'char': 'uint8'}


def rclpy_type_of(desc) -> str:
    """rosbags field description -> the type string of get_fields_and_field_types()."""
    kind, arg = desc
    if kind == Nodetype.BASE:
        typ, bound = arg
        if typ == 'string':
            return f'string<{bound}>' if bound else 'string'
        return _BASE_TO_RCLPY.get(typ, typ)
    if kind == Nodetype.NAME:
        pkg, _, name = arg.split('/')
        return f'{pkg}/{name}'
    inner, count = arg
    inner_str = rclpy_type_of(inner)
    if kind == Nodetype.ARRAY:
        return f'{inner_str}[{count}]'
    assert kind == Nodetype.SEQUENCE
    return f'sequence<{inner_str}, {count}>' if count else f'sequence<{inner_str}>'


def sample(cls, seed: int = 0):
    """A message with non-default values in every field (nested types included)."""
    msg = cls()
    for i, (field, typ) in enumerate(cls.get_fields_and_field_types().items()):
        k = seed + i + 1
        if typ.startswith('sequence<'):
            inner = typ[len('sequence<'):-1].split(',')[0]
            value = [_scalar(inner, k + j) for j in range(3)]
        elif typ.endswith(']'):
            inner, n = typ[:-1].split('[')
            value = [_scalar(inner, k + j) for j in range(int(n))]
        else:
            value = _scalar(typ, k)
        setattr(msg, field, value)
    return msg


def _scalar(typ: str, k: int):
    if typ in ('double', 'float'):
        return k + 0.25
    if typ.startswith(('uint', 'int')):
        return k % 100
    if typ == 'boolean':
        return k % 2 == 1
    if typ.startswith('string'):
        return f'value-{k}-\u00e9'
    if '/' in typ:
        return sample(msg_class(typ), k * 10)
    raise AssertionError(f'no sample for type {typ}')


def assert_same(rclpy_msg, rosbags_msg, path: str = 'msg') -> None:
    """Field-by-field comparison of an rclpy message and a rosbags message object."""
    for field, typ in rclpy_msg.get_fields_and_field_types().items():
        a = getattr(rclpy_msg, field)
        b = getattr(rosbags_msg, field)
        where = f'{path}.{field}'
        if typ.startswith('sequence<') or typ.endswith(']'):
            assert len(a) == len(b), where
            for j, (x, y) in enumerate(zip(a, b)):
                if hasattr(x, 'get_fields_and_field_types'):
                    assert_same(x, y, f'{where}[{j}]')
                else:
                    assert x == y, f'{where}[{j}]: {x!r} != {y!r}'
        elif hasattr(a, 'get_fields_and_field_types'):
            assert_same(a, b, where)
        else:
            assert a == b, f'{where}: {a!r} != {b!r}'


# --------------------------------------------------------------------------- install state
def test_install_is_up_to_date():
    ok, reason = build_interfaces.is_up_to_date(
        PREFIX.resolve(), build_interfaces.compute_input_hash(PREFIX.resolve()))
    assert ok, f'installed mwcv_msgs is stale: {reason}; {BUILD_HINT}'


def test_every_msg_file_is_generated():
    assert MSG_NAMES, 'no .msg files found'
    for name in MSG_NAMES:
        assert hasattr(mwcv_msg_mod, name), f'mwcv_msgs.msg.{name} missing; {BUILD_HINT}'
        installed = PREFIX / 'share' / 'mwcv_msgs' / 'msg' / f'{name}.msg'
        assert installed.read_text() == (PKG_SRC / 'msg' / f'{name}.msg').read_text()


def test_installed_into_the_venv():
    import mwcv_msgs

    assert Path(mwcv_msgs.__file__).resolve().is_relative_to(PREFIX.resolve())
    for ts in ('rosidl_generator_c', 'rosidl_typesupport_c', 'rosidl_typesupport_fastrtps_c',
               'rosidl_typesupport_introspection_c', 'rosidl_generator_py'):
        assert (PREFIX / 'lib' / f'libmwcv_msgs__{ts}.so').is_file(), ts


def test_ament_index_lookup_like_the_ros_wheels():
    # The ROS wheels' packages are found by ament_index_python when the venv is on
    # AMENT_PREFIX_PATH; mwcv_msgs is registered in the same index.
    code = textwrap.dedent('''
        from ament_index_python import get_package_share_directory, get_resource
        content, _ = get_resource('rosidl_interfaces', 'mwcv_msgs')
        print(get_package_share_directory('mwcv_msgs'))
        print(get_package_share_directory('std_msgs'))
        print(content)
    ''')
    env = {'PATH': '/usr/bin:/bin', 'AMENT_PREFIX_PATH': sys.prefix}
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True,
                         timeout=60, check=True).stdout
    lines = out.splitlines()
    assert Path(lines[0]) == PREFIX / 'share' / 'mwcv_msgs'
    for name in MSG_NAMES:
        assert f'msg/{name}.msg' in lines


def test_imports_in_a_clean_environment():
    code = ('from mwcv_msgs.msg import WheelCommands\n'
            'from rclpy.serialization import serialize_message\n'
            'print(len(serialize_message(WheelCommands(controller="pid"))))\n')
    proc = subprocess.run([sys.executable, '-c', code], env={'PATH': '/usr/bin:/bin'},
                          capture_output=True, text=True, timeout=60, cwd='/')
    assert proc.returncode == 0, proc.stderr
    assert int(proc.stdout) > 0


# --------------------------------------------------------------------------- per type
@pytest.mark.parametrize('name', MSG_NAMES)
def test_fields_match_msg_file(name, typestore):
    cls = getattr(mwcv_msg_mod, name)
    _consts, fields = rosbags_def(typestore, name)
    expected = {field: rclpy_type_of(desc) for field, desc in fields}
    actual = cls.get_fields_and_field_types()
    assert list(actual) == list(expected)  # same order
    assert actual == expected


@pytest.mark.parametrize('name', MSG_NAMES)
def test_constants_match_msg_file(name, typestore):
    cls = getattr(mwcv_msg_mod, name)
    consts, _fields = rosbags_def(typestore, name)
    for cname, _ctype, value in consts:
        assert getattr(cls, cname) == value, cname
    declared = {c for c, _, _ in consts}
    # the generated metaclass keeps the constants in a name-mangled dict
    exposed = set(getattr(cls.__class__, f'_Metaclass_{name}__constants'))
    assert exposed == declared


def test_wheel_commands_constants():
    from mwcv_msgs.msg import WheelCommands

    assert (WheelCommands.STATUS_OK, WheelCommands.STATUS_SATURATED,
            WheelCommands.STATUS_HOLD_STALE, WheelCommands.STATUS_INVALID_INPUT) == (0, 1, 2, 3)


@pytest.mark.parametrize('name', MSG_NAMES)
def test_rclpy_serialization_round_trip(name):
    cls = getattr(mwcv_msg_mod, name)
    for msg in (cls(), sample(cls)):
        raw = serialize_message(msg)
        assert isinstance(raw, bytes) and len(raw) >= 4
        back = deserialize_message(raw, cls)
        assert back == msg


@pytest.mark.parametrize('name', MSG_NAMES)
def test_rclpy_and_rosbags_cdr_agree(name, typestore):
    cls = getattr(mwcv_msg_mod, name)
    typename = f'mwcv_msgs/msg/{name}'
    msg = sample(cls)
    raw = serialize_message(msg)
    # rclpy -> rosbags
    decoded = typestore.deserialize_cdr(raw, typename)
    assert_same(msg, decoded)
    # rosbags -> rclpy (same layout; not byte for byte: Fast CDR leaves padding bytes
    # uninitialised where rosbags writes zeros)
    raw2 = bytes(typestore.serialize_cdr(decoded, typename))
    assert len(raw2) == len(raw)
    assert deserialize_message(raw2, cls) == msg


def test_wheel_commands_rclpy_to_rosbags(typestore):
    from mwcv_msgs.msg import WheelCommands

    msg = WheelCommands(r1=0.5, r2=-1.25, l1=3.0, l2=-7.5, status=WheelCommands.STATUS_SATURATED,
                        controller='fuzzy')
    msg.header.stamp.sec = 12
    msg.header.stamp.nanosec = 345
    msg.header.frame_id = 'base_link'
    decoded = typestore.deserialize_cdr(serialize_message(msg), 'mwcv_msgs/msg/WheelCommands')
    assert (decoded.r1, decoded.r2, decoded.l1, decoded.l2) == (0.5, -1.25, 3.0, -7.5)
    assert decoded.status == 1 and decoded.controller == 'fuzzy'
    assert (decoded.header.stamp.sec, decoded.header.stamp.nanosec) == (12, 345)
    assert decoded.header.frame_id == 'base_link'


def test_gnss_fixed_arrays_are_numpy():
    from mwcv_msgs.msg import GnssMeasurement

    m = GnssMeasurement(sat_position_ecef_m=[1.0, 2.0, 3.0])
    assert isinstance(m.sat_position_ecef_m, np.ndarray)
    assert m.sat_position_ecef_m.shape == (3,)
    assert m.sat_position_ecef_m.dtype == np.float64


@pytest.mark.parametrize('name', MSG_NAMES)
def test_type_hash_matches_rosbags(name, typestore):
    """RIHS01 hash that rosidl generated (type description JSON) == rosbags' computation."""
    typename = f'mwcv_msgs/msg/{name}'
    desc = json.loads((PREFIX / 'share' / 'mwcv_msgs' / 'msg' / f'{name}.json').read_text())
    hashes = {h['type_name']: h['hash_string'] for h in desc['type_hashes']}
    assert hashes[typename] == typestore.hash_rihs01(typename)
    # referenced types too (e.g. std_msgs/msg/Header as known to the Jazzy store)
    for other, value in hashes.items():
        assert value == typestore.hash_rihs01(other), other


# --------------------------------------------------------------------------- rclpy runtime
@pytest.fixture()
def ros_context(monkeypatch):
    import rclpy

    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    monkeypatch.setenv('ROS_DOMAIN_ID', str(DDS_DOMAIN_ID))
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DDS_DOMAIN_ID)
    try:
        yield ctx
    finally:
        ctx.try_shutdown()


# a domain of this worker's MWCV_TEST_DOMAIN_BASE range (a fixed id collided with a second
# checkout's suite running beside this one)
DDS_DOMAIN_ID = next_domain_id()


def _wait_for(predicate, timeout: float, executor=None, step: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        if executor is not None:
            executor.spin_once(timeout_sec=step)
        else:
            time.sleep(step)
    return predicate()


def test_runtime_type_hash_of_publishers(ros_context, typestore):
    """The hash the typesupport advertises on the graph == rosbags' RIHS01 hash."""
    from rclpy.node import Node

    node = Node('mwcv_hash_probe', context=ros_context)
    try:
        for name in MSG_NAMES:
            topic = f'/mwcv_hash_probe/{name.lower()}'
            node.create_publisher(getattr(mwcv_msg_mod, name), topic, 1)
            assert _wait_for(lambda t=topic: node.get_publishers_info_by_topic(t), 5.0)
            (info,) = node.get_publishers_info_by_topic(topic)
            assert info.topic_type == f'mwcv_msgs/msg/{name}'
            assert str(info.topic_type_hash) == typestore.hash_rihs01(f'mwcv_msgs/msg/{name}')
    finally:
        node.destroy_node()


_PUBLISHER_SCRIPT = textwrap.dedent('''
    import sys, time
    import rclpy
    from rclpy.node import Node
    from mwcv_msgs.msg import WheelCommands

    rclpy.init()
    node = Node('mwcv_test_wheel_pub')
    pub = node.create_publisher(WheelCommands, '/mwcv_test/wheel_commands', 10)
    msg = WheelCommands(r1=0.5, r2=-1.25, l1=3.0, l2=-7.5,
                        status=WheelCommands.STATUS_HOLD_STALE, controller='hinf')
    msg.header.frame_id = 'base_link'
    print('ready', flush=True)
    deadline = time.monotonic() + float(sys.argv[1])
    seq = 0
    while time.monotonic() < deadline:
        if pub.get_subscription_count() > 0:
            msg.header.stamp.sec = seq
            pub.publish(msg)
            seq += 1
        rclpy.spin_once(node, timeout_sec=0.05)
    node.destroy_node()
    rclpy.shutdown()
''')


def test_wheel_commands_between_two_processes(ros_context, typestore):
    """A WheelCommands published by another process arrives over Fast DDS."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from mwcv_msgs.msg import WheelCommands

    # The publisher runs with a minimal environment: nothing but the domain settings.
    env = {'PATH': '/usr/bin:/bin', 'ROS_DOMAIN_ID': str(DDS_DOMAIN_ID),
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'HOME': os.environ.get('HOME', '/tmp')}
    proc = subprocess.Popen([sys.executable, '-c', _PUBLISHER_SCRIPT, '60'], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL, cwd='/')
    node = Node('mwcv_test_wheel_sub', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    received: list[WheelCommands] = []
    try:
        sub = node.create_subscription(
            WheelCommands, '/mwcv_test/wheel_commands', received.append,
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))

        def publisher_alive():
            if proc.poll() is not None:
                raise AssertionError(f'publisher exited early ({proc.returncode}): '
                                     f'{proc.stderr.read()}')
            return sub.get_publisher_count() > 0

        assert _wait_for(publisher_alive, 30.0, executor), 'publisher never matched'
        assert _wait_for(lambda: len(received) >= 2 or proc.poll() is not None, 30.0, executor), \
            'no message received'
        msg = received[-1]
        assert isinstance(msg, WheelCommands)
        assert (msg.r1, msg.r2, msg.l1, msg.l2) == (0.5, -1.25, 3.0, -7.5)
        assert msg.status == WheelCommands.STATUS_HOLD_STALE
        assert msg.controller == 'hinf' and msg.header.frame_id == 'base_link'
        assert not any(math.isnan(v) for v in (msg.r1, msg.r2, msg.l1, msg.l2))
        # The remote endpoint advertises the same type hash as rosbags computes.
        infos = node.get_publishers_info_by_topic('/mwcv_test/wheel_commands')
        assert infos and all(str(i.topic_type_hash) == typestore.hash_rihs01(
            'mwcv_msgs/msg/WheelCommands') for i in infos)
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        if proc.poll() is None:
            proc.kill()
        try:
            proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:  # pragma: no cover
            pass
