# recorder_node: record live topics into a crash-safe MCAP bag in rosbag2's layout.
#   ros2 run delay_rl_ros recorder_node --ros-args --params-file config/recorder_node.yaml
# Read a bag with `delay-rl bag info BAG`; after a crash, `delay-rl bag repair BAG` adds the index.
/**:  # any node name or namespace this file is given to (the ROS convention)
  ros__parameters:
    # Bag folder to create (must not exist or be empty). Empty: bags/rosbag2_YYYY_MM_DD-HH_MM_SS.
    output: ""
    # Chunk compression: none | zstd.
    compression: zstd
    # Seconds (0 < x <= 1) a received message may wait in memory before it is committed to disk;
    # the most a SIGKILL/crash can lose.
    flush_period: 0.5
    # A chunk is also committed once it holds this many bytes / messages.
    chunk_size: 1048576
    max_cache_messages: 10000
    # What to record. No `topics` and an empty topic_regex record every topic. Uncomment to pick:
    # topics: ["/joint_states", "command"]   # relative names resolve in the node's namespace
    topic_regex: ""          # also record topics matching this (re.search; anchor with ^...$)
    exclude_regex: ""        # never record topics matching this
    include_hidden_topics: false
    # Seconds between looks at the graph for topics that appeared.
    discovery_period: 0.5
    # KEEP_LAST depth of each recording subscription (reliability follows the publishers): the
    # backlog DDS may hold while the recorder is busy; 10000 = 0.5 s at 20 kHz without loss.
    qos_depth: 10000
    # Messages drained from one subscription per executor callback (throughput batching).
    max_take_per_callback: 2000
    # fsync the file at every commit (survives power loss, costs disk I/O).
    fsync: false
    # Seconds between /diagnostics messages (written, committed, dropped inputs; WARN once an
    # input was dropped). 0 disables.
    diagnostics_period: 1.0
