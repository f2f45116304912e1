"""Where the nodes of a graph run: a *placement* handed to the orchestrator (issue 19: it branched
on ``if self.netns is not None`` in four places).

* :class:`OneHost` - every node on this machine's network, as a graph normally runs.
* :class:`Netns` - a graph split over several "hosts" (the graph's ``hosts:`` layout,
  :mod:`mwcv_bringup.launch.layout`): Linux network namespaces joined by a veth pair, so that the
  split can be run and tested anywhere we are root::

    netns <tag>-sim                         netns <tag>-autonomy
    plant + IMU/compass/GNSS emulators      fusion, heading_ctrl, planner, recorder,
                                            the orchestrator's monitor node
    lo, <tag>a 10.77.0.1/24  <== veth ==>   <tag>b 10.77.0.2/24, lo

  It creates and removes the namespaces and the veth idempotently (``lo`` up, the addresses, a
  multicast route), reads the veth byte counters, takes the link down and up (tests), gives the
  command prefix of a node's host (``ip netns exec NAME``) and can run a block of this
  process's code in a host (:meth:`Netns.entered`: ``setns`` of the calling thread only, so the
  orchestrator's monitor participant lives on its host while the process itself stays where it
  was).

Both have the orchestrator's interface: ``env()`` (the DDS environment of every process),
``up()`` / ``down()``, ``summary()`` (a line for the log, or None), ``monitor(env)`` (a context
in which the orchestrator creates its own participant) and ``command_prefix(spec)``.
"""
from __future__ import annotations

import argparse
import atexit
import contextlib
import ctypes
import ipaddress
import os
import re
import shutil
import subprocess
import sys
import itertools
import threading
from pathlib import Path
from typing import Iterator

from mwcv_bringup.launch.layout import HostsError, HostsLayout, load_layout, ros_env_overrides

CLONE_NEWNET = 0x40000000
_IFNAME_MAX = 15  # IFNAMSIZ - 1
_tags = itertools.count()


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

    def summary(self) -> str:
        return f"hosts ({self.layout.name}): {self.describe()}; DDS over UDP only"

    def command_prefix(self, spec) -> list[str]:
        """``ip netns exec NAME`` of the node's host (it execs the node: same pid)."""
        return self.prefix(self.layout.host_of(spec.name, getattr(spec, "host", None)))

    def describe(self) -> str:
        parts = [f"{h}: netns {self.ns[h]}, {self.ifname[h]} {self.address[h]}/{self.prefixlen}" for h in self.hosts]
        return "; ".join(parts)


class OneHost:
    """Every node on this machine's own network: nothing to create, no command prefix."""

    def env(self) -> dict[str, str]:
        return {}

    def up(self) -> "OneHost":
        return self

    def down(self) -> None:
        pass

    def summary(self) -> str | None:
        return None

    @contextlib.contextmanager
    def monitor(self, env: dict[str, str]) -> Iterator[None]:
        """The monitor runs in this process: give it the same isolation as the children."""
        for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTRTPS_DEFAULT_PROFILES_FILE"):
            os.environ[k] = env[k]
        os.environ.pop("ROS_LOCALHOST_ONLY", None)
        yield

    def command_prefix(self, spec) -> list[str]:
        return []


def placement_for(graph) -> "OneHost | Netns":
    """The namespaces a graph runs on (its ``hosts:`` layout), or :class:`OneHost`.

    Checks every node's ``host:`` against the layout, and that namespaces can be created here.
    """
    pinned = {n.name: n.host for n in graph.nodes if getattr(n, "host", None)}
    ref = getattr(graph, "hosts", None)
    if ref is None:
        if pinned:
            raise HostsError(f"nodes {sorted(pinned)} have a 'host:' but the graph has no hosts layout "
                             "(add 'hosts: two_hosts' to the graph or run with --hosts two_hosts)")
        return OneHost()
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


def register(sub) -> None:
    p = sub.add_parser("hosts", help="create/remove the network namespaces of a hosts layout (two_hosts)")
    p.add_argument("hosts_verb", choices=("up", "down", "status", "clean"),
                   help="up/down/status: the namespaces of LAYOUT with --tag; clean: remove those left "
                        "by runs that were killed (mw<pid>x<n>-* whose process is gone)")
    p.add_argument("layout", nargs="?", default="two_hosts", help="layout YAML or shipped name (default: %(default)s)")
    p.add_argument("--tag", default="mwcv", help="namespace/interface name prefix (default: %(default)s)")
    p.set_defaults(func=_hosts_cmd)
