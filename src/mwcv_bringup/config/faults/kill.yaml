# A node killed mid-run (mwcv up GRAPH --faults kill): the orchestrator sends `signal` to the node
# once the graph's time passes at_s (sim time under use_sim_time). Its policy then applies: a
# respawnable node (heading_ctrl in the shipped graphs) is restarted and the loop recovers; a
# required node's death ends the run with "required node 'NAME' exited with code -9" (exit code
# 1) and a finalised bag.
seed: 0
faults:
  - kind: kill
    node: heading_ctrl          # a node name of the graph
    at_s: 12.0                  # [s]
    signal: SIGKILL             # SIGKILL (default), SIGTERM, SIGINT or a number
