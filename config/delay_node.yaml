# delay_node: relays any topic (raw CDR bytes, never deserialised) with an added transport delay.
#   delay_node --ros-args --params-file config/delay_node.yaml \
#     -r input:=/joint_states -r output:=/joint_states_delayed
# Two instances (observation path and command path): give each its own name,
#   -r __node:=obs_delay   /   -r __node:=cmd_delay
# and put their parameters under that name instead of (or besides) `delay_node:`.
# Every value below is the node's built-in default.
/**:  # any node name or namespace this file is given to (the ROS convention)
  ros__parameters:
    # Relative names, so `-r input:=... -r output:=...` remaps them.
    input_topic: input
    output_topic: output
    # Message type, e.g. "sensor_msgs/msg/JointState". Empty: taken from the publishers on
    # input_topic (the node retries every discovery_period s until one appears). Set it to
    # start relaying before any publisher exists.
    type: ""
    # Mean added delay [s] (>= 0). Can be changed at run time (SetParameters); the new value
    # applies to messages received afterwards.
    delay: 0.0
    # Jitter half-width [s] (>= 0): each message waits delay + U(-jitter, +jitter), clipped at 0.
    # Run-time settable.
    jitter: 0.0
    # Probability in [0, 1] that a received message is dropped (Bernoulli per message).
    # Run-time settable.
    drop_probability: 0.0
    # true: a message never leaves before its predecessor (jitter delays, never reorders).
    # false: jitter may reorder messages.
    keep_order: true
    # Messages held at most. When full, a new message evicts the OLDEST held one (like a
    # KEEP_LAST history); evictions are counted as dropped_overflow in /diagnostics.
    max_queue: 1000
    # Seed of the jitter and drop draws; -1 = random (from the OS).
    seed: -1
    # false: schedule on the node clock (follows /clock when use_sim_time is true).
    # true: schedule on the steady wall clock, whatever use_sim_time says.
    use_wall_clock: false
    # true: a dedicated thread sleeps until each message is due (release error p50 < 0.1 ms)
    # whenever the schedule clock is the wall/system clock. false, or use_sim_time, uses a ROS
    # timer on the node clock re-armed for the next due message (p50 ~0.5 ms late on wall time).
    release_thread: true
    # Release thread: wake up to this much [s] early and yield-spin the rest; the margin adapts
    # to the measured wake-up lateness (p90) and this caps it. 0 = never spin.
    release_spin_max: 0.001
    # SCHED_FIFO priority (1-99) of the release thread, so releases keep time on a loaded
    # machine (the equalizer's accuracy is the release's); 0 = normal scheduling. Without the
    # permission (CAP_SYS_NICE or an rtprio limit) the node warns and runs on.
    thread_priority: 0
    # KEEP_LAST depth of the input subscription and the output publisher. Reliability and
    # durability are copied from the discovered publishers (reliable / transient_local only if
    # all publishers are); with `type` set and no publisher yet: subscription BEST_EFFORT,
    # publisher RELIABLE, both VOLATILE.
    qos_depth: 10
    # Seconds between looks for a publisher on input_topic while none has been found.
    discovery_period: 0.2
    # Seconds between diagnostic_msgs/DiagnosticArray messages on /diagnostics (0 = off):
    # received, relayed, dropped_random, dropped_overflow, dropped_malformed, queue_depth,
    # release_error_p50/p99/max [s].
    diagnostics_period: 1.0
    # The equalizer (a play-back buffer, core/timing/equalizer.py): off | fixed | quantile.
    # On, each stamped message (the learner's JointState command) leaves at its header stamp
    # + D, after the injected delay above; one ready after that deadline leaves at once and is
    # counted late (late, late_fraction, late_mean/p99/max in /diagnostics). A zero_torque
    # command is never held. The stamps must be on the node clock (use_wall_clock false).
    equalize: "off"
    # fixed: D [s] > 0 (must not be below delay - jitter). quantile: the starting D (0: the
    # first estimate).
    equalize_target: 0.0
    # quantile: D follows this quantile of the measured delay (stamp to ready), in (0, 1).
    equalize_quantile: 0.99
    # quantile: measured delays in the estimate (and in the measured minimum).
    equalize_window: 200
    # quantile: fraction of the gap between D and the estimate closed per message (slow).
    equalize_rate: 0.02
    # quantile: bounds of D [s]; a message stamped ahead of the clock is held at most the upper.
    equalize_min_target: 0.0
    equalize_max_target: 0.5
    # quantile: messages measured before D is first set (until then they pass unheld).
    equalize_warmup: 20
    # same: relay the bytes. float64_multi_array (with equalize): publish each JointState's
    # effort as std_msgs/Float64MultiArray, the ros2_control effort controller's command.
    output_format: same
