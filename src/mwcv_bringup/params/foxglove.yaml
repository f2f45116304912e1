# Foxglove bridge node (mwcv_bringup.nodes.foxglove_node). Defaults live in foxglove_node.py (PARAMS).
/**:
  ros__parameters:
    address: 127.0.0.1            # interface the WebSocket server binds (127.0.0.1: this machine only)
    port: 8765                    # TCP port (0: any free port; mwcv up --foxglove-port)
    port_file: ""                 # write the bound port here once listening ("" = don't; mwcv up sets it)
    discovery_period_s: 1.0       # how often the graph's topics are listed [s, wall]
    time_period_s: 0.1            # server time broadcast period under use_sim_time [s, wall]
    request_period_s: 0.05        # client (un)subscriptions applied this often [s, wall]
    queue_depth: 100              # history depth of the DDS subscriptions [messages]
    message_backlog: 1024         # messages queued per client before the oldest is dropped
