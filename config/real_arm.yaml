# learner_node next to a ros2_control arm (docs/REAL_ARM.md §2): only what differs from
# config/learner_node.yaml (the node's defaults). Copy it, edit it for your arm, and give the
# SAME file to training and to the learner, so that the checkpoint's trained_for matches:
#   ros2 run delay_rl_ros delay-rl train arm --params-file my_arm.yaml --delay-from identify.json --out arm.ckpt
#   ros2 launch delay_rl_ros real_arm.launch.py params_file:=my_arm.yaml
# (a learner refuses a checkpoint trained for another torque grid, h, goal, joint names, arm
# model, table size or method, in one line naming the difference).
/**:  # any node name or namespace this file is given to (the ROS convention)
  ros__parameters:
    joint_names: ["shoulder_joint", "elbow_joint"]  # the effort controller's `joints`, in order
    publish_ros2_control: true  # commands as Float64MultiArray on effort_controller/commands
    delay_source: "identify"    # no actuation echo on a real arm: identified from joint_states
    control_period: 0.05        # h, whatever the joint_states rate
    torque_limits: [0.6, 0.4]   # ±Nm per joint: a range safe on YOUR arm at any pose
    torque_steps: 5
    identify_arm: [0.4, 1.25, 0.8, 0.066, 0.043, 0.2, 0.2, 0.08, 0.02]  # l1 m1 m2 I1 I2 c1 c2 b1 b2 (SI)
    reset_service: ""           # no reset on a real arm: episodes are time slices
    episode_duration: 3.0
    end_on_goal: true           # the absorbing goal protocol (train arm --goal absorbing)
    table_size: 1048576
    checkpoint: ""              # set on the command line: -p checkpoint:=$HOME/arm.ckpt
