# sim_node: the two-link arm of Schuitema et al. 2010 (Sec. IV-B) as a live ROS 2 plant.
#   sim_node --ros-args --params-file config/sim_node.yaml
# Every value below is the node's default; all parameters are read-only after start.
# Topics: joint_states (out), command + effort_controller/commands (in), actuation_echo (out),
# /clock (out, only when real_time_factor != 1), /diagnostics (out); service ~/reset.
/**:  # any node name or namespace this file is given to (the ROS convention)
  ros__parameters:
    # sim: stamped JointState commands on `command`, an echo per applied command on
    # actuation_echo. ros2_control: what a real arm behind ros2_control offers --
    # joint_states (default every 2 ms), Float64MultiArray on effort_controller/commands only,
    # no echo; the true effect instants go to sim/actuation_truth (tests and bags only); the
    # last command holds indefinitely (as JointGroupEffortController), command_timeout unused.
    hardware_profile: "sim"

    # Plant engine. analytic: the paper's arm (the numbers under arm: below), the reference.
    # mujoco: a MuJoCo model -- `model` is an MJCF or URDF file, or the name of a shipped one
    # (two_link_arm.xml: the paper's arm; vertical_two_link_arm.xml: in the vertical plane with
    # gravity, goal pose upright); `joints` the model's joints to actuate ([] = all; two here).
    plant: "analytic"
    model: ""
    joints: []

    # Names of the two joints in joint_states; a JointState command may name them in any order
    # (or leave `name` empty to mean this order). Must match the URDF (urdf/two_link_arm.urdf).
    joint_names: ["joint1", "joint2"]

    # Control step h in sim seconds: one joint_states message per period, stamped at the
    # instant the state was integrated to (multiples of h). The paper uses 0.05; >= 0.001 works.
    publish_period: 0.05

    # Watchdog, sim seconds: no valid command for this long -> zero torque from exactly then on
    # (logged); the next valid command resumes.
    command_timeout: 0.25

    # Sim seconds per wall second. 1.0: sim time is the system clock. Any other value: sim time
    # starts at the system time of the start, runs this many times as fast, and /clock is
    # published -- run the other nodes with use_sim_time:=true.
    real_time_factor: 1.0

    # Sim seconds between /clock messages (in addition to one before every joint state), used
    # only when real_time_factor != 1. Granularity of the other nodes' sim-time timers.
    clock_period: 0.01

    # [phi1, phi2, dphi1, dphi2] (rad, rad/s) at start and on ~/reset. Empty: random angles,
    # uniform in [-pi, pi), velocities 0 (the offline environment's convention).
    start_state: []

    # Random starts when start_state is empty: uniform (angles in [-pi, pi), at rest) or model
    # (plant mujoco: the model's home keyframe +- 0.1 rad at rest; the vertical arm hangs).
    start_distribution: "uniform"

    # Seed of the random start states; -1 seeds from the OS.
    seed: -1

    # Longest RK4 sub-step in sim seconds (0.01 = 5 sub-steps per 0.05 s step, as in the paper).
    max_substep: 0.01

    # Wall seconds between /diagnostics messages (drops by reason, watchdog, period jitter).
    diagnostics_period: 1.0

    # Wall seconds the state thread busy-waits before each deadline for a regular period
    # (0 = sleep only). Capped at half the wall period; costs that much CPU per tick.
    spin_margin: 0.0003

    # Seconds between the (throttled) warnings about dropped commands.
    drop_warn_period: 2.0

    # SCHED_FIFO priority (1-99) of the state thread, for a regular period on a loaded machine
    # (like ros2_control's controller_manager); 0 = normal scheduling. Without the permission
    # (CAP_SYS_NICE or an rtprio limit) the node warns and runs with normal scheduling.
    thread_priority: 50

    # CPUs the state thread may run on, as taskset lists them ("1", "0,2-3"); "" = no change.
    # Isolate one (isolcpus=...) for the most regular period. Falls back with a warning.
    cpu_affinity: ""

    # mlockall the process (current and future pages) when the state thread starts, so a
    # tick never waits for a page-in. Needs RLIMIT_MEMLOCK or CAP_IPC_LOCK; else a warning.
    lock_memory: false

    # Sim seconds: when the state thread gets the CPU late, the ticks it missed are still
    # published, oldest first, each stamped at its exact measurement instant (a real sensor
    # samples on time; only its transport is late), as long as they are at most this old.
    # Older ones are skipped and counted in /diagnostics ticks_skipped. 0 = always jump to the
    # latest tick.
    late_tick_window: 0.1

    # Sim seconds from a command's arrival to its effect inside the drive (a serial bus, a
    # motor driver), +- actuation_jitter (uniform, clipped at 0; the order is kept). Nobody
    # tells the learner.
    actuation_latency: 0.0
    actuation_jitter: 0.0

    # Reality knobs: how "the real arm" differs from the model, for either plant; all off.
    # Every link's mass and inertia x mass_scale (a payload); viscous damping x damping_scale.
    mass_scale: 1.0
    damping_scale: 1.0
    # Coulomb friction at every joint, N m (analytic: -f tanh(v / 0.05 rad/s); mujoco: its
    # frictionloss). Rotor inertia reflected at every joint, kg m^2.
    coulomb_friction: 0.0
    armature: 0.0
    # First-order lag from commanded to applied torque: time constant, s (0 = none). The
    # published effort is the applied torque.
    motor_lag: 0.0

    # Sensors. Standard deviations of Gaussian noise on the published positions (rad) and
    # velocities (rad/s), from the seeded stream (seed + 2).
    position_noise: 0.0
    velocity_noise: 0.0
    # Encoder resolution: positions quantized to 2 pi / 2^bits (12 bits = 1.53 mrad); 0 = off.
    encoder_bits: 0
    # joint_states.velocity: "measured", "none" (empty array) or "nan_filled" (NaN per joint,
    # what joint_state_broadcaster publishes for a joint without a velocity interface).
    velocity_output: "measured"
    # true: accumulated angles of continuous joints (joint_state_broadcaster's way, 2 pi + 0.1
    # after a turn); false: angles in [-pi, pi).
    unwrapped_positions: false

    # Start the run (sim time, the first state) only once joint_states and actuation_echo each
    # have this many subscribers: DDS sends a reader that matches late none of the states published before,
    # so a recorder started with the stack would miss the first ones. 0 = start at once.
    # `delay-rl bringup --record` sets it to its readers of joint_states.
    wait_for_subscribers: 0

    # Physical parameters of the arm (SI units; docs/DESIGN.md §4). Keep the URDF in step.
    arm:
      l1: 0.4     # length of link 1, m
      m1: 1.25    # mass of link 1, kg
      m2: 0.8     # mass of link 2, kg
      I1: 0.066   # inertia of link 1 about its centre of mass, kg m^2
      I2: 0.043   # inertia of link 2 about its centre of mass, kg m^2
      c1: 0.2     # joint 1 to the centre of mass of link 1, m
      c2: 0.2     # joint 2 to the centre of mass of link 2, m
      b1: 0.08    # viscous damping of joint 1, kg/s
      b2: 0.02    # viscous damping of joint 2, kg/s
