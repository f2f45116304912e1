"""Run a graph split over several "hosts": Linux network namespaces joined by a veth pair.

Where users outgrow one computer, ROS 2's own distribution (DDS discovery over UDP) is the
engine. This module builds two hosts on one machine so that the split can be run and tested
anywhere we are root::

    netns <tag>-sim                         netns <tag>-autonomy
    plant + IMU/compass/GNSS emulators      fusion, heading_ctrl, planner, recorder,
                                            the orchestrator's monitor node
    lo, <tag>a 10.77.0.1/24  <== veth ==>   <tag>b 10.77.0.2/24, lo

* :class:`HostsLayout` is the layout file (``config/two_hosts.yaml``, ``mwcv up GRAPH --hosts
  two_hosts``): the hosts with their addresses, the default host, the host of the orchestrator's
  own monitor node, which node runs where, and the discovery settings (see docs/two_hosts.md);
* :class:`Netns` creates and removes the namespaces and the veth idempotently (``lo`` up, the
  addresses, a multicast route), reads the veth byte counters, takes the link
  down and up (tests), gives the command prefix of a host (``ip netns exec NAME``) and can run a
  block of this process's code in a host (:meth:`Netns.entered`: ``setns`` of the calling
  thread only, so the orchestrator's monitor participant lives on its host while the process
  itself stays where it was).

Shared memory must be off in this mode: ``/dev/shm`` is the same directory in every network
namespace, so Fast DDS's SHM transport would carry the data past the veth and the "two hosts"
would be a fiction. :func:`ros_env_overrides` gives the environment that does this
(``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``, ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``, and the
UDP-only profile ``config/fastdds_udp.xml``).
"""
from __future__ import annotations

import argparse
import atexit
import contextlib
import ctypes
import importlib.resources
import ipaddress
import os
import re
import shutil
import subprocess
import sys
import itertools
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator


CLONE_NEWNET = 0x40000000
LAYOUT_KEYS = {"name", "description", "hosts", "default", "orchestrator", "nodes", "subnet", "discovery",
               "static_peers"}
DISCOVERY_MODES = ("subnet", "static_peers")
_IFNAME_MAX = 15  # IFNAMSIZ - 1
_tags = itertools.count()


class HostsError(RuntimeError):
    """The hosts cannot be set up (not root, no ``ip``, no netns support) or the layout is wrong."""


# ---------------------------------------------------------------------------------------- layout
@dataclass
class HostsLayout:
    """Which node runs on which host (a network namespace), and how the hosts discover each other."""

    name: str
    hosts: list[str]
    default: str
    orchestrator: str
    nodes: dict[str, str] = field(default_factory=dict)  # node name -> host
    subnet: str = "10.77.0.0/24"
    discovery: str = "subnet"
    source: Path | None = None
    description: str = ""

    def host_of(self, node_name: str, explicit: str | None = None) -> str:
        host = explicit or self.nodes.get(node_name, self.default)
        if host not in self.hosts:
            raise HostsError(f"node '{node_name}': unknown host '{host}' (hosts: {', '.join(self.hosts)})")
        return host

    def addresses(self) -> dict[str, str]:
        """host -> address (in host order: .1, .2, ...)."""
        net = ipaddress.ip_network(self.subnet)
        hosts = list(net.hosts())
        return {h: str(hosts[i]) for i, h in enumerate(self.hosts)}


def builtin_layout(name: str) -> Path:
    return Path(str(importlib.resources.files("mwcv_bringup").joinpath("config", f"{name}.yaml")))


def load_layout(ref: str | Path | dict) -> HostsLayout:
    """A layout from a YAML file, the name of a shipped one (``two_hosts``) or a dict."""
    source = None
    if isinstance(ref, dict):
        data = dict(ref)
    else:
        from .graph import read_yaml_file
        path, data = read_yaml_file(ref, builtin_layout, HostsError, "hosts layout")
        source = path
        if not isinstance(data, dict):
            raise HostsError(f"{path}: a hosts layout must be a mapping with 'hosts'")
    where = source or "hosts layout"
    bad = set(data) - LAYOUT_KEYS
    if bad:
        raise HostsError(f"{where}: unknown keys {sorted(bad)} (allowed: {sorted(LAYOUT_KEYS)})")
    hosts = data.get("hosts")
    if not isinstance(hosts, list) or len(hosts) != 2 or len(set(map(str, hosts))) != 2:
        raise HostsError(f"{where}: 'hosts' must list exactly two host names (one veth pair joins them)")
    hosts = [str(h) for h in hosts]
    for h in hosts:
        if not re.fullmatch(r"[a-z][a-z0-9_]{0,15}", h):
            raise HostsError(f"{where}: host name '{h}' must be lower case letters, digits, '_' (<= 16 chars)")
    default = str(data.get("default", hosts[-1]))
    orch = str(data.get("orchestrator", default))
    nodes = {str(k): str(v) for k, v in (data.get("nodes") or {}).items()}
    for h in (default, orch, *nodes.values()):
        if h not in hosts:
            raise HostsError(f"{where}: unknown host '{h}' (hosts: {', '.join(hosts)})")
    discovery = str(data.get("discovery", "subnet"))
    if discovery not in DISCOVERY_MODES:
        raise HostsError(f"{where}: discovery must be one of {DISCOVERY_MODES}, got '{discovery}'")
    subnet = str(data.get("subnet", "10.77.0.0/24"))
    try:
        net = ipaddress.ip_network(subnet)
    except ValueError as exc:
        raise HostsError(f"{where}: subnet: {exc}") from None
    if net.version != 4 or net.num_addresses < 4:
        raise HostsError(f"{where}: subnet must be an IPv4 network with room for two hosts, got {subnet}")
    return HostsLayout(name=str(data.get("name", source.stem if source else "hosts")), hosts=hosts, default=default,
                       orchestrator=orch, nodes=nodes, subnet=subnet, discovery=discovery, source=source,
                       description=str(data.get("description", "")))


def udp_profile() -> str:
    return str(importlib.resources.files("mwcv_bringup").joinpath("config", "fastdds_udp.xml"))


def ros_env_overrides(layout: HostsLayout) -> dict[str, str]:
    """Environment for every process of a split graph: DDS over UDP only, discovery past localhost.

    ``subnet``: SPDP multicast on the veth (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET).
    ``static_peers``: unicast discovery to the other hosts' addresses (ROS_STATIC_PEERS), with the
    range still SUBNET (under LOCALHOST rmw_fastrtps would bind to 127.0.0.1 and use SHM).
    """
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
           "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4", "FASTRTPS_DEFAULT_PROFILES_FILE": udp_profile()}
    if layout.discovery == "static_peers":
        env["ROS_STATIC_PEERS"] = ";".join(layout.addresses().values())
    return env


# ---------------------------------------------------------------------------------------- netns
def _run(cmd: list[str], check: bool = True) -> subprocess.CompletedProcess:
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=30)
    if check and r.returncode != 0:
        raise HostsError(f"`{' '.join(cmd)}` failed ({r.returncode}): {(r.stderr or r.stdout).strip()}")
    return r


def netns_unavailable_reason(try_create: bool = False) -> str | None:
    """Why network namespaces cannot be created here (None: they can).

    ``try_create``: also create and remove a scratch namespace (root without CAP_SYS_ADMIN, e.g.
    in an unprivileged container, passes the other checks but fails there)."""
    if sys.platform != "linux":
        return f"network namespaces need Linux (this is {sys.platform})"
    if shutil.which("ip") is None:
        return "the `ip` command (iproute2) is not installed"
    if os.geteuid() != 0:
        return "creating network namespaces needs root (run as root or with CAP_NET_ADMIN + CAP_SYS_ADMIN)"
    if not Path("/proc/self/ns/net").exists():
        return "the kernel has no network namespace support (/proc/self/ns/net missing)"
    if try_create:
        name = f"mw{os.getpid()}x99-probe"
        r = _run(["ip", "netns", "add", name], check=False)
        _run(["ip", "netns", "del", name], check=False)
        if r.returncode != 0:
            return f"`ip netns add` failed: {(r.stderr or r.stdout).strip()}"
    return None


def _setns(fd: int) -> None:
    libc = ctypes.CDLL("libc.so.6", use_errno=True)
    if libc.setns(fd, CLONE_NEWNET) != 0:
        err = ctypes.get_errno()
        raise HostsError(f"setns failed: {os.strerror(err)}")


def refresh_fastdds_interfaces() -> bool:
    """Make Fast DDS look up this thread's network interfaces again (True: done).

    Fast DDS 2.14 caches the interface list process-wide (``eprosima::SystemInfo``) at the first
    lookup: a participant created later in another namespace would announce the addresses of
    the first one's (measured: a monitor created in the autonomy namespace after a participant
    in the root namespace received nothing). ``SystemInfo::update_interfaces()`` refreshes it.
    A no-op when the library is not loaded yet (its first lookup will then be in this thread).
    """
    lib = None
    try:
        for line in Path("/proc/self/maps").read_text().splitlines():
            if "libfastrtps.so" in line:
                lib = line.split()[-1]
                break
    except OSError:
        return False
    if lib is None:
        return False
    try:
        fn = getattr(ctypes.CDLL(lib, mode=os.RTLD_NOLOAD), "_ZN8eprosima10SystemInfo17update_interfacesEv")
    except (OSError, AttributeError):
        return False
    fn.restype = ctypes.c_uint32  # ReturnCode_t: one uint32, returned in a register
    fn.argtypes = []
    return fn() == 0


def default_tag() -> str:
    """``mw<pid>x<n>``: unique per run (xdist workers, concurrent users) and traceable to its process."""
    return f"mw{os.getpid()}x{next(_tags) % 100}"


def stale_namespaces() -> list[str]:
    """Namespaces ``mw<pid>x<n>-<host>`` whose process is gone (left by a SIGKILLed run)."""
    r = _run(["ip", "netns", "list"], check=False)
    out = []
    for line in r.stdout.splitlines():
        m = re.fullmatch(r"mw(\d+)x\d+-[a-z][a-z0-9_]*", line.split()[0]) if line.strip() else None
        if m and not Path(f"/proc/{m.group(1)}").exists():
            out.append(line.split()[0])
    return out


class Netns:
    """Two network namespaces ``<tag>-<host>`` joined by a veth pair ``<tag>a`` / ``<tag>b``.

    ``up()`` and ``down()`` are idempotent; use as a context manager to always remove them.
    Removing a namespace also destroys the veth end in it (and so the pair).
    """

    def __init__(self, layout: HostsLayout, tag: str | None = None) -> None:
        self.layout = layout
        self.tag = tag or default_tag()
        if len(self.tag) + 1 > _IFNAME_MAX or not re.fullmatch(r"[a-z][a-z0-9]*", self.tag):
            raise HostsError(f"tag '{self.tag}': lower case letters and digits, at most {_IFNAME_MAX - 1} chars")
        self.hosts = list(layout.hosts)
        self.ns = {h: f"{self.tag}-{h}" for h in self.hosts}
        self.ifname = {h: f"{self.tag}{'ab'[i]}" for i, h in enumerate(self.hosts)}
        self.address = layout.addresses()
        self.prefixlen = ipaddress.ip_network(layout.subnet).prefixlen
        self._lock = threading.Lock()
        self.created = False

    # ------------------------------------------------------------------ setup / teardown
    def __enter__(self) -> "Netns":
        self.up()
        return self

    def __exit__(self, *exc) -> None:
        self.down()

    def existing(self) -> set[str]:
        r = _run(["ip", "netns", "list"], check=False)
        return {line.split()[0] for line in r.stdout.splitlines() if line.strip()}

    def up(self, keep: bool = False) -> "Netns":
        """Create (or complete) the namespaces and the link; raises HostsError with the reason.

        They are removed when this process exits (atexit) unless ``keep`` (``mwcv hosts up``)."""
        reason = netns_unavailable_reason()
        if reason:
            raise HostsError(f"cannot create the hosts: {reason}")
        a, b = self.hosts
        try:
            have = self.existing()
            for h in self.hosts:
                if self.ns[h] not in have:
                    _run(["ip", "netns", "add", self.ns[h]])
                if not self.created:
                    self.created = True
                    if not keep:
                        atexit.register(self.down)  # also when the process ends on an exception
                self.ip(h, "link", "set", "lo", "up")
            if self.ip(a, "link", "show", self.ifname[a], check=False).returncode != 0:
                # a half-made pair from an interrupted run: start again
                self.ip(b, "link", "del", self.ifname[b], check=False)
                _run(["ip", "link", "del", self.ifname[a]], check=False)
                _run(["ip", "link", "add", self.ifname[a], "netns", self.ns[a], "type", "veth",
                      "peer", "name", self.ifname[b], "netns", self.ns[b]])
            for h in self.hosts:
                dev = self.ifname[h]
                self.ip(h, "addr", "replace", f"{self.address[h]}/{self.prefixlen}", "dev", dev)
                self.ip(h, "link", "set", dev, "up", "multicast", "on")
                # multicast (SPDP: 239.255.0.1) out of the veth. Fast DDS does not need it (it sets
                # the interface per socket; measured without), tools that use the route do
                self.ip(h, "route", "replace", "224.0.0.0/4", "dev", dev)
        except HostsError as exc:
            self.down()
            msg = str(exc)
            if "Operation not permitted" in msg or "Permission denied" in msg:
                raise HostsError(f"cannot create the hosts (namespaces not permitted here): {msg}") from None
            raise
        return self

    def down(self) -> None:
        """Remove both namespaces (and with them the veth pair); silent if they are gone."""
        have = self.existing() if shutil.which("ip") else set()
        for h in self.hosts:
            if self.ns[h] in have:
                _run(["ip", "netns", "del", self.ns[h]], check=False)
        self.created = False

    # ------------------------------------------------------------------ use
    def ip(self, host: str, *args: str, check: bool = True) -> subprocess.CompletedProcess:
        return _run(["ip", "-n", self.ns[host], *args], check=check)

    def prefix(self, host: str) -> list[str]:
        """Command prefix that runs a program on ``host``."""
        return ["ip", "netns", "exec", self.ns[host]]

    def counters(self, host: str) -> dict[str, int]:
        """Byte and packet counters of ``host``'s veth end (rx/tx as seen by that host)."""
        out = {}
        for k in ("rx_bytes", "tx_bytes", "rx_packets", "tx_packets"):
            r = subprocess.run([*self.prefix(host), "cat", f"/sys/class/net/{self.ifname[host]}/statistics/{k}"],
                               capture_output=True, text=True, timeout=10)
            out[k] = int(r.stdout.strip()) if r.returncode == 0 and r.stdout.strip() else -1
        return out

    def set_link(self, up: bool) -> None:
        """Take the link down (both ends) or bring it back up (tests: messages stop / resume)."""
        for h in self.hosts:
            self.ip(h, "link", "set", self.ifname[h], "up" if up else "down")
        if up:
            for h in self.hosts:
                self.ip(h, "route", "replace", "224.0.0.0/4", "dev", self.ifname[h])

    @contextlib.contextmanager
    def entered(self, host: str) -> Iterator[None]:
        """Run the block's code (this thread, and threads it starts) in ``host``'s namespace.

        Only the calling thread switches (setns); sockets and threads created inside the block
        stay on ``host`` after it. The thread returns to its own namespace at the end.
        """
        with self._lock:
            own = os.open("/proc/thread-self/ns/net", os.O_RDONLY)
            try:
                target = os.open(f"/run/netns/{self.ns[host]}", os.O_RDONLY)
                try:
                    _setns(target)
                finally:
                    os.close(target)
                try:
                    refresh_fastdds_interfaces()
                    yield
                finally:
                    _setns(own)
                    refresh_fastdds_interfaces()
            finally:
                os.close(own)

    @contextlib.contextmanager
    def monitor(self, env: dict[str, str]) -> Iterator[None]:
        """For creating this process's own participant (the orchestrator's monitor): on the
        layout's orchestrator host, with the split graph's DDS environment; ``os.environ`` and
        the thread's namespace are restored afterwards (the test process runs other graphs too)."""
        keys = ("ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_BUILTIN_TRANSPORTS",
                "ROS_STATIC_PEERS", "ROS_LOCALHOST_ONLY")
        saved = {k: os.environ.get(k) for k in keys}
        try:
            for k in keys:
                if env.get(k) is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = env[k]
            with self.entered(self.layout.orchestrator):
                yield
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v

    def env(self) -> dict[str, str]:
        return ros_env_overrides(self.layout)

    def describe(self) -> str:
        parts = [f"{h}: netns {self.ns[h]}, {self.ifname[h]} {self.address[h]}/{self.prefixlen}" for h in self.hosts]
        return "; ".join(parts)


def hosts_for(graph) -> Netns | None:
    """The namespaces a graph runs on (its ``hosts:`` layout), or None for a one-host graph.

    Checks every node's ``host:`` against the layout, and that namespaces can be created here.
    """
    pinned = {n.name: n.host for n in graph.nodes if getattr(n, "host", None)}
    ref = getattr(graph, "hosts", None)
    if ref is None:
        if pinned:
            raise HostsError(f"nodes {sorted(pinned)} have a 'host:' but the graph has no hosts layout "
                             "(add 'hosts: two_hosts' to the graph or run with --hosts two_hosts)")
        return None
    if isinstance(ref, str) and graph.source is not None and not Path(ref).is_absolute() \
            and (graph.source.parent / ref).is_file():
        ref = graph.source.parent / ref
    layout = load_layout(ref)
    for name, host in pinned.items():
        layout.host_of(name, host)
    reason = netns_unavailable_reason()
    if reason:
        raise HostsError(f"graph '{graph.name}' is split over hosts ({layout.name}) but network namespaces "
                         f"cannot be created here: {reason}")
    return Netns(layout)


def node_host(net: Netns, spec) -> str:
    return net.layout.host_of(spec.name, getattr(spec, "host", None))


# ---------------------------------------------------------------------------------------- CLI
def _hosts_cmd(ns: argparse.Namespace) -> int:
    try:
        layout = load_layout(ns.layout)
        net = Netns(layout, tag=ns.tag)
        if ns.hosts_verb == "up":
            net.up(keep=True)
            print(net.describe())
            for h in net.hosts:
                print(f"run on {h}: {' '.join(net.prefix(h))} mwcv node ...")
            env = " ".join(f"{k}={v}" for k, v in ros_env_overrides(layout).items())
            print(f"environment: {env}")
        elif ns.hosts_verb == "clean":
            stale = stale_namespaces()
            for name in stale:
                _run(["ip", "netns", "del", name], check=False)
            print(f"removed {len(stale)} stale namespace(s){': ' + ', '.join(stale) if stale else ''}")
        elif ns.hosts_verb == "down":
            net.down()
            print(f"removed {', '.join(net.ns.values())} (if they existed)")
        else:
            have = net.existing()
            for h in net.hosts:
                state = "up" if net.ns[h] in have else "absent"
                line = f"{h}: netns {net.ns[h]} {state}"
                if state == "up":
                    line += f", {net.ifname[h]} {net.counters(h)}"
                print(line)
    except HostsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


# ---------------------------------------------------------------------------------------- latency
_LAT_TOPIC = "/mwcv_hosts_latency"


def _latency_role(role: str, seconds: float, rate_hz: float, executor: str) -> int:
    """One side of the latency probe: ``pub`` sends sensor_msgs/Imu stamped with the wall clock
    (CLOCK_REALTIME is the same in every namespace) at rate_hz; ``sub`` prints one JSON line."""
    import json
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Imu
    rclpy.init()
    node = rclpy.create_node(f"mwcv_latency_{role}")
    if executor == "events":
        from rclpy.experimental import EventsExecutor
        ex = EventsExecutor()
    else:
        from rclpy.executors import SingleThreadedExecutor
        ex = SingleThreadedExecutor()
    ex.add_node(node)
    lat: list[int] = []
    seqs: list[int] = []
    sent = [0]
    t_first = [None]
    if role == "pub":
        pub = node.create_publisher(Imu, _LAT_TOPIC, qos_profile_sensor_data)
        msg = Imu()
        msg.header.frame_id = "imu_link"

        def tick() -> None:
            if pub.get_subscription_count() == 0:
                return
            t = time.time_ns()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t, 1_000_000_000)
            msg.angular_velocity.x = float(sent[0])  # sequence number: loss = gaps
            pub.publish(msg)
            sent[0] += 1
        node.create_timer(1.0 / rate_hz, tick)
    else:
        def on_msg(m) -> None:
            now = time.time_ns()
            if t_first[0] is None:
                t_first[0] = now
            if now - t_first[0] > 1_000_000_000:  # after the first second (discovery, warm-up)
                lat.append(now - (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec))
                seqs.append(int(m.angular_velocity.x))
        node.create_subscription(Imu, _LAT_TOPIC, on_msg, qos_profile_sensor_data)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    if role == "sub":
        lat.sort()
        q = (lambda f: lat[min(len(lat) - 1, int(f * len(lat)))] * 1e-6) if lat else (lambda f: float("nan"))
        print(json.dumps({"n": len(lat), "p50_ms": q(0.5), "p90_ms": q(0.9), "p99_ms": q(0.99),
                          "max_ms": lat[-1] * 1e-6 if lat else float("nan"),
                          "expected": (seqs[-1] - seqs[0] + 1) if seqs else 0}), flush=True)
    else:
        print(json.dumps({"sent": sent[0]}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def measure_latency(seconds: float = 10.0, rate_hz: float = 200.0, executor: str = "events",
                    domain_id: int | None = None) -> dict[str, dict]:
    """Publisher -> subscriber latency of a 100-byte-class sensor message in three placements:
    both in one namespace as a one-host graph runs them (LOCALHOST: shared memory), both in one
    namespace over UDP (the transport alone), and across the veth (sim -> autonomy, UDP)."""
    import json
    from .orchestrator import ros_env
    domain = domain_id if domain_id is not None else 1 + (os.getpid() * 7919) % 101
    net = Netns(load_layout("two_hosts"))
    layout_env = ros_env_overrides(net.layout)
    base = ros_env(domain, None)
    base.pop("ROS_LOG_DIR", None)
    udp = dict(base, **layout_env)
    cases = {"same host, default (LOCALHOST: shared memory)": ([], [], base),
             "same host, UDP only (one namespace, loopback)": (net.prefix("autonomy"), net.prefix("autonomy"), udp),
             "across the veth (sim -> autonomy, UDP)": (net.prefix("sim"), net.prefix("autonomy"), udp)}
    out = {}
    with net:
        for name, (pre_pub, pre_sub, env) in cases.items():
            cmd = [sys.executable, "-m", "mwcv_bringup.hosts", "_latency"]
            c0 = net.counters("autonomy")
            sub = subprocess.Popen([*pre_sub, *cmd, "sub", str(seconds + 2.0), str(rate_hz), executor], env=env,
                                   stdout=subprocess.PIPE, text=True)
            pub = subprocess.Popen([*pre_pub, *cmd, "pub", str(seconds + 2.5), str(rate_hz), executor], env=env,
                                   stdout=subprocess.PIPE, text=True)
            res = json.loads(sub.communicate(timeout=seconds + 60)[0].strip().splitlines()[-1])
            pub.communicate(timeout=60)
            c1 = net.counters("autonomy")
            res["veth_rx_bytes"] = c1["rx_bytes"] - c0["rx_bytes"]
            out[name] = res
    return out


def register(sub) -> None:
    p = sub.add_parser("hosts", help="create/remove the network namespaces of a hosts layout (two_hosts)")
    p.add_argument("hosts_verb", choices=("up", "down", "status", "clean"),
                   help="up/down/status: the namespaces of LAYOUT with --tag; clean: remove those left "
                        "by runs that were killed (mw<pid>x<n>-* whose process is gone)")
    p.add_argument("layout", nargs="?", default="two_hosts", help="layout YAML or shipped name (default: %(default)s)")
    p.add_argument("--tag", default="mwcv", help="namespace/interface name prefix (default: %(default)s)")
    p.set_defaults(func=_hosts_cmd)

    p = sub.add_parser("hosts-latency", help="pub->sub latency: same host (SHM, UDP) vs across the two_hosts veth")
    p.add_argument("--seconds", type=float, default=10.0, help="measured window per case (default: %(default)s)")
    p.add_argument("--rate", type=float, default=200.0, help="messages per second (default: %(default)s)")
    p.add_argument("--executor", default="events", choices=("events", "single"))
    p.set_defaults(func=_latency_cmd)


def _latency_cmd(ns: argparse.Namespace) -> int:
    reason = netns_unavailable_reason()
    if reason:
        print(f"error: cannot create the hosts: {reason}", file=sys.stderr)
        return 2
    print(f"sensor_msgs/Imu at {ns.rate:g} Hz, best effort, {ns.executor} executor, {ns.seconds:g} s per case "
          "(after 1 s of warm-up); latency = receive wall time - stamp")
    for name, r in measure_latency(ns.seconds, ns.rate, ns.executor).items():
        print(f"  {name:48s} p50 {r['p50_ms']:6.3f} ms  p90 {r['p90_ms']:6.3f} ms  "
              f"p99 {r['p99_ms']:7.3f} ms  max {r['max_ms']:7.2f} ms  ({r['n']}/{r['expected']} received)  veth rx {r['veth_rx_bytes']} B")
    return 0


if __name__ == "__main__" and len(sys.argv) == 6 and sys.argv[1] == "_latency":
    sys.exit(_latency_role(sys.argv[2], float(sys.argv[3]), float(sys.argv[4]), sys.argv[5]))
