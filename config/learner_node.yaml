# learner_node defaults (ros2 run delay_rl_ros learner_node --ros-args --params-file this.yaml)
/**:  # any node name or namespace this file is given to (the ROS convention)
  ros__parameters:
    algorithm: "dSARSA(0.92)"   # dSARSA(λ) | SARSA(λ) | dQ(λ) | dQ(0) | Q(λ) | SARSA(λ)+aug
    alpha: 0.4                  # learning rate α (divided by the 16 tilings)
    gamma: 0.98                 # discount γ
    epsilon: 0.05               # ε-greedy exploration
    seed: -1                    # agent RNG seed; -1 = random
    control_period: 0.05        # h, the learner's control period (s); joint_states may be faster
    delay_source: "echo"        # echo | estimate (receipt − stamp: misses the command path) | fixed | identify (real arm)
    fixed_delay_steps: 0.74     # τ when delay_source is fixed
    actuation_latency: 0.0      # added to the estimate without echo (s)
    identify_max_delay: 0.15    # identify: longest control delay searched for (s)
    identify_half_window: 0.025 # identify: half-width of the fit (s; < h − 2·jitter)
    identify_max_cost_ratio: 0.5 # identify: accept a fit if the torque step cuts the residual variance to this
    identify_use_velocity: true # identify: fit joint_states.velocity where the hardware measures it
    identify_use_effort: true   # identify: fit joint_states.effort (measured current/torque)
    identify_arm: [0.4, 1.25, 0.8, 0.066, 0.043, 0.2, 0.2, 0.08, 0.02]  # l1 m1 m2 I1 I2 c1 c2 b1 b2: the arm model
    identify_model: ""  # or the arm's MJCF/URDF: its mass matrix and damping replace identify_arm
    echo_timeout: 0.5           # a command not echoed within this counts as lost (s)
    delay_window: 21            # samples in the running median of the control delay
    effective_action: "measured" # measured (when each command really acted) | median (eq. 9, τ = median/h)
    episode_duration: 3.0       # s (60 steps of 0.05 s)
    goal_angle: 0.17            # eq. (14) goal region |φ| < goal_angle (rad) ...
    goal_velocity: 0.2          # ... and |φ̇| < goal_velocity (rad/s)
    # goal_pose: [1.5708, 0.0]  # centre of the goal region per joint (rad), e.g. the vertical arm
    #                           # upright (train arm --plant mujoco prints it); default: the pose 0
    end_on_goal: false          # true: absorbing goal (terminal, no bootstrap); false: hold
    train: true                 # false: greedy policy (ε = 0), no updates, checkpoint only read
    augment_steps: 1            # previous actions in the state of SARSA(λ)+aug
    state_widths: "pi"          # pi: π/10 rad, π rad/s | paper: 1/12 rad, 1/6 rad/s
    table_size: 4194304         # tile-coding hash table (2^22 weights)
    arm_description: ""         # the arm: an arm_description YAML, a MuJoCo model, or a checkpoint
    #                           # (its arm; what train arm says to deploy with); "": the paper's
    #                           # arm shape from joint_names, torque_limits/steps, goal_*, state_widths
    joint_names: ["joint1", "joint2"]
    torque_limits: [1.5, 1.0]   # torque grid range per joint, ±Nm (the paper's arm)
    torque_steps: 5             # torques per joint: 5 × 5 = 25 actions
    qos_depth: 500              # joint_states/echo queue: waits while the learner is busy
    publish_ros2_control: false # also publish std_msgs/Float64MultiArray effort commands
    reset_service: "/sim_node/reset"  # called between episodes; "" for none (real arm)
    checkpoint: ""              # resume from / save to this file ("" = no checkpoints)
    trust_pickle: false         # also read an old pickle checkpoint (runs code: only your own)
    checkpoint_period: 30.0     # wall s between checkpoints (written in the background)
    # Real-time settings (docs/RELIABILITY.md), each optional; refused ones are a warning.
    thread_priority: 0          # SCHED_FIFO 1-99 for the observation thread; 0 = normal
    cpu_affinity: ""            # CPUs for that thread, e.g. "1" or "0,2-3"; "" = no change
    lock_memory: false          # mlockall after start-up (the weights are never paged out)
    gap_tolerance: 5.0          # > this many periods between states: episode interrupted, no update across
    stamp_tolerance: 2.0        # a stamp further ahead of the node clock than this is dropped (s)
    state_timeout: 1.0          # wall s without joint_states: episode interrupted, zero torque, /diagnostics ERROR
    reset_timeout: 2.0          # wall s a reset call may take before a new episode starts without it
    # ros2_control's joint states (docs/REAL_ARM.md)
    estimate_velocity: false    # estimate missing/NaN velocities from the stamped positions
    # continuous_joints: [joint1, joint2]  # unwrapped positions: wrapped to (-π, π] (default: none)
    # Safety (docs/REAL_ARM.md): a violation commands zero torque and disarms until ~/arm
    # position_limits: [-3.0, 3.0, -2.5, 2.5]  # [low, high] per joint (rad); default: none
    max_speed: 0.0              # |joint velocity| limit (rad/s); 0 = none
    rearm_after_silence: false  # false: a silence of state_timeout disarms until ~/arm
    max_torque_step: 0.0        # Nm a command may change per control step (slew limit); 0 = none
    diagnostics_period: 1.0     # wall s between /diagnostics messages (0: only on news)
