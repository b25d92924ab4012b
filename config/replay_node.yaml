# replay_node: publish a bag's messages with their original timing (like `ros2 bag play`).
#   ros2 run delay_rl_ros replay_node --ros-args --params-file config/replay_node.yaml -p bag:=BAG
#   delay-rl replay BAG [--rate 2 --loop --clock ...]   (the same node, in-process)
# Every value below is the node's default; all parameters are read-only after start.
# Published: every selected recorded topic under its recorded (absolute) name, raw CDR bytes with
# the recorded type; /clock (only with publish_clock); /diagnostics (published count, lateness).
/**:  # any node name or namespace this file is given to (the ROS convention)
  ros__parameters:
    # Bag folder (with or without metadata.yaml) or .mcap/.db3 file. Required.
    bag: ""
    # Playback speed factor (> 0): 2.0 plays twice as fast, 0.5 at half speed.
    rate: 1.0
    # Seconds into the bag to start from (>= 0), and bag seconds to play from there (0 = to the
    # end).
    start_offset: 0.0
    duration: 0.0
    # Replay the window again and again (/clock jumps back at each pass).
    loop: false
    # What to replay. No `topics` and an empty topic_regex replay every recorded topic.
    # topics: ["/joint_states", "/actuation_echo"]
    topic_regex: ""          # also replay topics matching this (re.search; anchor with ^...$)
    exclude_regex: ""        # never replay topics matching this, e.g. "^/(rosout|parameter_events)$"
    # Command topics (command, command_undelayed, */commands such as
    # effort_controller/commands, joint_trajectory, cmd_vel) are left out unless this is true:
    # a real arm's bag replayed next to a live controller would drive the arm.
    include_commands: false
    # Publish a recorded topic under another name ("from:=to"); --ros-args -r /from:=/to works too.
    # remap: ["/joint_states:=/replayed/joint_states"]
    # Publish /clock with the bag time every clock_period wall seconds and before every message,
    # for nodes run with use_sim_time:=true.
    publish_clock: false
    clock_period: 0.01
    # KEEP_LAST depth of every publisher. Reliability/durability follow the bag's
    # offered_qos_profiles (reliable / transient_local only if every recorded publisher was).
    qos_depth: 100
    # Hold the start until every replayed topic has this many matched subscriptions (0 = do not
    # wait), at most wait_timeout seconds; then pause start_delay seconds.
    wait_for_subscribers: 0
    wait_timeout: 10.0
    start_delay: 0.0
    # The replay thread sleeps until spin_margin seconds before each due time, then yields until
    # it is due (precision vs CPU).
    spin_margin: 0.001
    # Exit (code 0) after the last message when not looping.
    exit_when_done: true
    # Before exiting, wait up to ack_timeout s for every subscriber to acknowledge every message
    # (rosbag2's --wait-for-all-acked): a reliable message whose first sending missed is sent
    # again only while the replay lives. "auto": when a replayed topic is a learner's input
    # (joint_states, actuation_echo); "always"; "never".
    wait_for_acked: "auto"
    ack_timeout: 5.0
    # Seconds between /diagnostics messages (0 disables).
    diagnostics_period: 1.0
