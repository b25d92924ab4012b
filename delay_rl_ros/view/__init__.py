"""The live view of the loop (Foxglove WebSocket protocol): the arm's frames from its URDF,
the goal region, the channel table, the server. ROS-free: ``nodes/foxglove_node.py`` feeds it."""
