"""ros2 launch delay_rl_ros closed_loop.launch.py [delay:=0.037] [jitter:=0.0]
    [real_time_factor:=1.0] [algorithm:='dSARSA(0.92)'] [record:=BAG] [seed:=-1]
    [foxglove_port:=8765] [equalize:=off|0.05|p99]

The same graph as ``delay-rl bringup`` (``delay_rl_ros.graph.closed_loop_graph``): sim_node,
a delay_node on the command path and learner_node, plus recorder_node when ``record`` is set
and foxglove_node (the live view on ws://127.0.0.1:PORT) when ``foxglove_port`` is.
"""

from delay_rl_ros.graph import closed_loop_graph, launch_description

ARGUMENTS = {
    "delay": ("0.037", "command-path delay (s)"),
    "jitter": ("0.0", "± uniform jitter (s)"),
    "real_time_factor": ("1.0", "> 1: simulator faster than real time, /clock"),
    "algorithm": ("dSARSA(0.92)", "learner algorithm"),
    "record": ("", "bag folder to record every topic to (empty: no recording)"),
    "seed": ("-1", "seed of every node (-1: random)"),
    "foxglove_port": ("", "serve the live view to Foxglove on this port (empty: no view)"),
    "equalize": ("off", "hold each command to its state's stamp + D: off, D in seconds (the "
                        "learner is told tau = D/h) or pNN (D = that quantile of the delay)"),
}


def _graph(value: dict[str, str]):
    return closed_loop_graph(
        delay=float(value["delay"]), jitter=float(value["jitter"]),
        real_time_factor=float(value["real_time_factor"]), algorithm=value["algorithm"],
        record=value["record"] or None, seed=int(value["seed"]),
        foxglove={"port": int(value["foxglove_port"])} if value["foxglove_port"] else None,
        equalize=value["equalize"])


def generate_launch_description():
    return launch_description(ARGUMENTS, _graph)
