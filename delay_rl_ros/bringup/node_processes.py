"""The closed loop's node processes: where each executable is, starting them with their logs,
stopping them in order (shared by ``delay-rl bringup``, the main job and ``bench live``)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from delay_rl_ros.graph import PACKAGE, NodeSpec
from delay_rl_ros.processes import spawn, stop_process_group


def executable_command(exe: str) -> list[str]:
    """Where ``ros2 run`` would find ``exe``; else the venv's script; else ``python -m``."""
    try:
        from ament_index_python.packages import get_package_prefix

        path = Path(get_package_prefix(PACKAGE)) / "lib" / PACKAGE / exe
        if path.is_file() and os.access(path, os.X_OK):
            return [str(path)]
    except Exception:  # noqa: BLE001 - not in an ament index
        pass
    script = Path(sys.executable).with_name(exe)
    if script.is_file():
        return [str(script)]
    found = shutil.which(exe)
    return [found] if found else [sys.executable, "-m", f"delay_rl_ros.nodes.{exe}"]


def node_command(spec: NodeSpec) -> list[str]:
    """The command line that starts ``spec``'s node: its executable, then ``--ros-args``."""
    return [*executable_command(spec.executable), "--ros-args", *spec.ros_args()]


class Processes:
    """The started nodes; ``stop`` sends SIGINT, waits, then SIGKILLs what is left."""

    def __init__(self, env: dict, log_dir: Path) -> None:
        self.env = env
        self.log_dir = log_dir
        self.procs: list[tuple[NodeSpec, subprocess.Popen, object]] = []

    def start(self, spec: NodeSpec) -> None:
        log = open(self.log_dir / f"{spec.name}.log", "w")  # noqa: SIM115 - closed in stop()
        proc = spawn(node_command(spec), env=self.env, stdout=log, stderr=subprocess.STDOUT,
                     stdin=subprocess.DEVNULL)
        self.procs.append((spec, proc, log))

    def dead(self) -> list[str]:
        return [spec.name for spec, proc, _ in self.procs if proc.poll() is not None]

    def exit_code(self, name: str) -> int | None:
        return next(proc.poll() for spec, proc, _ in self.procs if spec.name == name)

    def tail(self, name: str, lines: int = 15) -> str:
        path = self.log_dir / f"{name}.log"
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])

    def stop(self, timeout: float = 5.0) -> None:
        """Last started first (bringup starts the sim last and the recorder first): the sim
        stops sending, the learner stops while idle and saves, the recorder gets everything."""
        for _, proc, log in reversed(self.procs):
            stop_process_group(proc, timeout)
            log.close()
