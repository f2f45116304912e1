"""The hosts layout of a graph split over several "hosts" (``config/two_hosts.yaml``, ``mwcv up
GRAPH --hosts two_hosts``): the hosts with their addresses, the default host, the host of the
orchestrator's own monitor node, which node runs where, and the discovery settings (see
docs/two_hosts.md); and the DDS environment every process of such a graph gets.

Shared memory must be off in this mode: ``/dev/shm`` is the same directory in every network
namespace, so Fast DDS's SHM transport would carry the data past the veth and the "two hosts"
would be a fiction. :func:`ros_env_overrides` gives the environment that does this
(``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``, ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``, and the
UDP-only profile ``config/fastdds_udp.xml``). The placement on network namespaces is
:mod:`mwcv_bringup.launch.placement`; the latency benchmark :mod:`mwcv_bringup.bench.hosts_latency`.
"""
from __future__ import annotations

import importlib.resources
import ipaddress
import re
from dataclasses import dataclass, field
from pathlib import Path

from mwcv_bringup.graph import read_yaml_file

LAYOUT_KEYS = {"name", "description", "hosts", "default", "orchestrator", "nodes", "subnet", "discovery",
               "static_peers"}
DISCOVERY_MODES = ("subnet", "static_peers")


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
