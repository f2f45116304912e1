"""Hosts layouts and the network-namespace helper (mwcv_bringup.launch.layout, mwcv_bringup.launch.placement): layout checks, the node ->
host mapping, the command prefix and DDS environment the orchestrator gives a split graph, and
(as root) creating/removing the namespaces idempotently."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from mwcv_bringup.launch import layout as L
from mwcv_bringup.launch import placement as H
from mwcv_bringup.graph import GraphError, load_graph

PLANT = {"name": "plant", "node": "plant", "clock_source": True}
CTRL = {"name": "heading_ctrl", "node": "heading_ctrl"}


def _graph(tmp_path: Path, **extra):
    spec = {"name": "g", "nodes": [dict(PLANT), dict(CTRL)]}
    for k, v in extra.items():
        if k in ("plant_host", "ctrl_host"):
            spec["nodes"][0 if k == "plant_host" else 1]["host"] = v
        else:
            spec[k] = v
    p = tmp_path / "graph.yaml"
    p.write_text(yaml.safe_dump(spec))
    return load_graph(p)


def test_shipped_layout_puts_the_plant_on_sim_and_the_rest_on_autonomy():
    lay = L.load_layout("two_hosts")
    assert lay.hosts == ["sim", "autonomy"] and lay.default == "autonomy" and lay.orchestrator == "autonomy"
    assert lay.host_of("plant") == "sim" and lay.host_of("fusion") == "autonomy" and lay.host_of("recorder") == "autonomy"
    assert lay.host_of("plant", explicit="autonomy") == "autonomy"  # a node's own host: wins
    assert lay.addresses() == {"sim": "10.77.0.1", "autonomy": "10.77.0.2"}


@pytest.mark.parametrize("data, match", [
    ({"hosts": ["a"]}, "exactly two"),
    ({"hosts": ["a", "a"]}, "exactly two"),
    ({"hosts": ["a", "B"]}, "lower case"),
    ({"hosts": ["a", "b"], "default": "c"}, "unknown host 'c'"),
    ({"hosts": ["a", "b"], "nodes": {"plant": "x"}}, "unknown host 'x'"),
    ({"hosts": ["a", "b"], "discovery": "multicast"}, "discovery must be one of"),
    ({"hosts": ["a", "b"], "subnet": "10.0.0.0/31"}, "room for two"),
    ({"hosts": ["a", "b"], "hostz": 1}, "unknown keys"),
])
def test_bad_layouts_are_errors(data, match):
    with pytest.raises(H.HostsError, match=match):
        L.load_layout(data)


def test_graph_keys_host_and_hosts(tmp_path):
    g = _graph(tmp_path, hosts="two_hosts", ctrl_host="sim")
    assert g.hosts == "two_hosts" and g.node("heading_ctrl").host == "sim" and g.node("plant").host is None
    with pytest.raises(GraphError, match="'host' must be"):
        _graph(tmp_path, ctrl_host=3)
    with pytest.raises(GraphError, match="'hosts' must name"):
        _graph(tmp_path, hosts=[1, 2])


def test_hosts_for_checks_the_nodes_hosts(tmp_path, monkeypatch):
    monkeypatch.setattr(H, "netns_unavailable_reason", lambda: None)
    assert isinstance(H.placement_for(_graph(tmp_path)), H.OneHost)  # one host: nothing changes
    with pytest.raises(H.HostsError, match="no hosts layout"):
        H.placement_for(_graph(tmp_path, ctrl_host="sim"))
    with pytest.raises(H.HostsError, match="unknown host 'moon'"):
        H.placement_for(_graph(tmp_path, hosts="two_hosts", ctrl_host="moon"))
    (tmp_path / "mine.yaml").write_text(yaml.safe_dump({"hosts": ["left", "right"], "default": "left"}))
    net = H.placement_for(_graph(tmp_path, hosts="mine.yaml", ctrl_host="right"))  # relative to the graph
    assert net.hosts == ["left", "right"]
    monkeypatch.setattr(H, "netns_unavailable_reason", lambda: "needs root")
    with pytest.raises(H.HostsError, match="cannot be created here: needs root"):
        H.placement_for(_graph(tmp_path, hosts="two_hosts"))


def test_orchestrator_prefixes_commands_and_sets_udp_only_discovery(tmp_path, monkeypatch):
    monkeypatch.setattr(H, "netns_unavailable_reason", lambda: None)
    from mwcv_bringup.launch.orchestrator import Orchestrator
    orch = Orchestrator(_graph(tmp_path, hosts="two_hosts"), tmp_path / "run", 7)
    net = orch.placement
    (tmp_path / "run" / "params").mkdir(parents=True)
    plant, ctrl = orch.command(orch.graph.node("plant")), orch.command(orch.graph.node("heading_ctrl"))
    assert plant[:4] == ["ip", "netns", "exec", net.ns["sim"]] and plant[4] == sys.executable
    assert ctrl[:4] == ["ip", "netns", "exec", net.ns["autonomy"]]
    assert orch.env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
    assert orch.env["FASTDDS_BUILTIN_TRANSPORTS"] == "UDPv4"
    assert orch.env["FASTRTPS_DEFAULT_PROFILES_FILE"].endswith("fastdds_udp.xml")
    assert Path(orch.env["FASTRTPS_DEFAULT_PROFILES_FILE"]).is_file()
    assert "ROS_STATIC_PEERS" not in orch.env
    # one-host graphs are untouched
    plain = Orchestrator(_graph(tmp_path), tmp_path / "run2", 7)
    assert isinstance(plain.placement, H.OneHost) and plain.env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == os.environ.get(
        "MWCV_DISCOVERY_RANGE", "LOCALHOST")


def test_static_peers_mode_lists_both_addresses():
    env = L.ros_env_overrides(L.load_layout({"hosts": ["a", "b"], "discovery": "static_peers",
                                             "subnet": "10.9.8.0/29"}))
    assert env["ROS_STATIC_PEERS"] == "10.9.8.1;10.9.8.2" and env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"


def test_tags_are_unique_and_fit_interface_names():
    tags = {H.default_tag() for _ in range(5)}
    assert len(tags) == 5
    for t in tags:
        net = H.Netns(L.load_layout("two_hosts"), tag=t)
        assert all(len(n) <= 15 for n in net.ifname.values())
        assert t.startswith(f"mw{os.getpid()}x")
    with pytest.raises(H.HostsError, match="tag"):
        H.Netns(L.load_layout("two_hosts"), tag="a" * 15)


def test_stale_namespaces_are_those_of_dead_processes(monkeypatch):
    dead = 2 ** 22 + 12345  # above the default pid_max: no such process
    listing = f"mw{dead}x0-sim (id: 3)\nmw{os.getpid()}x0-sim\nother-ns\nmwcv-sim\n"
    monkeypatch.setattr(H, "_run", lambda cmd, check=True: subprocess.CompletedProcess(cmd, 0, listing, ""))
    assert H.stale_namespaces() == [f"mw{dead}x0-sim"]


def test_namespaces_up_down_idempotent_and_link_counters(netns_capable):
    assert H.netns_unavailable_reason(try_create=True) is None  # the scratch namespace: made and removed
    assert not [n for n in H.Netns(L.load_layout("two_hosts")).existing() if n.endswith("x99-probe")]
    net = H.Netns(L.load_layout("two_hosts"))
    try:
        net.up()
        net.up()  # again: completes/keeps, no error
        assert set(net.ns.values()) <= net.existing()
        for h in net.hosts:
            out = net.ip(h, "-br", "addr", "show", net.ifname[h]).stdout
            assert f"{net.address[h]}/24" in out and "UP" in out
            assert "UNKNOWN" in net.ip(h, "-br", "link", "show", "lo").stdout  # lo is up
        c = net.counters("sim")
        assert c["tx_bytes"] >= 0 and c["rx_packets"] >= 0
        # the tag's namespaces only: another run's are untouched
        net.set_link(False)
        assert "DOWN" in net.ip("sim", "-br", "link", "show", net.ifname["sim"]).stdout
        net.set_link(True)
        # this thread can step into a host and back
        own = os.readlink("/proc/thread-self/ns/net")
        with net.entered("sim"):
            assert os.stat("/proc/thread-self/ns/net").st_ino == os.stat(f"/run/netns/{net.ns['sim']}").st_ino
        assert os.readlink("/proc/thread-self/ns/net") == own
    finally:
        net.down()
        net.down()
    assert not set(net.ns.values()) & net.existing()


def test_not_root_is_a_clear_error(monkeypatch):
    monkeypatch.setattr(H.os, "geteuid", lambda: 1000)
    monkeypatch.setattr(H.shutil, "which", lambda _n: "/usr/sbin/ip")
    assert "needs root" in H.netns_unavailable_reason()
    with pytest.raises(H.HostsError, match="needs root"):
        H.Netns(L.load_layout("two_hosts")).up()


def test_cli_up_reports_a_clear_error_when_not_possible(tmp_path, monkeypatch, capsys):
    from mwcv_bringup.cli import main
    monkeypatch.setattr(H, "netns_unavailable_reason", lambda: "creating network namespaces needs root")
    assert main(["up", "heading_loop", "--hosts", "two_hosts", "--run-dir", str(tmp_path / "r")]) == 2
    assert "cannot be created here: creating network namespaces needs root" in capsys.readouterr().err
