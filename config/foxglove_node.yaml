# foxglove_node: the live loop in Foxglove/Lichtblick (Foxglove WebSocket protocol).
#   ros2 run delay_rl_ros foxglove_node --ros-args --params-file config/foxglove_node.yaml
# or `delay-rl bringup --foxglove [PORT]`; then open ws://127.0.0.1:8765 in Foxglove (README).
/**:  # any node name or namespace this file is given to (the ROS convention)
  ros__parameters:
    # Address to listen on. 127.0.0.1: this machine only. Another address (0.0.0.0: every
    # interface) shows the loop to whoever can reach it: set it only on purpose.
    host: "127.0.0.1"
    # TCP port of the WebSocket server (Foxglove's default 8765; 0 = any free port).
    port: 8765
    # Robot description; empty = the installed share/delay_rl_ros/urdf/two_link_arm.urdf.
    urdf: ""
    # Eq. (14)'s goal region |phi1|, |phi2| < goal_angle [rad], drawn on /goal_region.
    goal_angle: 0.17
    # Shortest seconds between two /tf messages (a display needs ~60 Hz; 0 = every state).
    transform_period: 0.016666666666666666
    # Seconds between re-sends of /robot_description and /goal_region (new subscribers get
    # them within 0.1 s anyway: the protocol has no latching).
    static_period: 2.0
    # Messages queued per client before its oldest are dropped (a slow client loses, no one
    # else does).
    backlog: 1024
    # Seconds between two takes of what arrived on the subscriptions (one executor round for a
    # batch instead of one per message: what keeps the node light at 500 Hz).
    poll_period: 0.01
    # KEEP_LAST depth of each best-effort subscription: what may arrive on one topic between
    # two polls (0.1 s at 500 Hz).
    qos_depth: 50
    # Seconds between /diagnostics messages (0 disables).
    diagnostics_period: 1.0
