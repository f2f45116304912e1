# Hosts layout (not a graph): run any graph split over two "hosts", i.e. two network namespaces
# joined by a veth pair on this machine, DDS over UDP across the link (no shared memory).
#   sudo mwcv up mission --hosts two_hosts          (or `hosts: two_hosts` in a graph file)
# Per-node `host:` keys in a graph override `nodes:` below. See docs/two_hosts.md.
name: two_hosts
description: the plant and its sensor emulators on "sim"; fusion, control, planning, recording and the orchestrator's monitor on "autonomy"
hosts: [sim, autonomy]        # exactly two; netns <tag>-sim and <tag>-autonomy, veth <tag>a / <tag>b
subnet: 10.77.0.0/24          # sim 10.77.0.1, autonomy 10.77.0.2 (each run has its own link: no clash)
default: autonomy             # host of every node not listed below (recorder, fusion, heading_ctrl, planner, ...)
orchestrator: autonomy        # where the orchestrator's own monitor node (readiness, clock, progress) runs
discovery: subnet             # subnet: SPDP multicast on the veth; static_peers: unicast to the other host (ROS_STATIC_PEERS)
nodes:
  plant: sim                  # the simulated plant with the IMU, compass and GNSS emulators
  player: sim                 # a bag played in place of the plant (replay graphs)
