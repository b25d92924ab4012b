"""The package as colcon builds it: executables where ``ros2 run`` looks, share files in the
ament index. (``ros2`` itself is not installable here, so ``ros2 run`` is emulated by its lookup:
ament prefix of the package + ``lib/<pkg>/<exe>``.)"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = "delay_rl_ros"
EXECUTABLES = ["delay-rl", "sim_node", "delay_node", "learner_node", "recorder_node",
               "replay_node", "foxglove_node"]
SKIP = shutil.ignore_patterns(".venv", ".git", "build", "install", "log", "out", "results",
                              "__pycache__", "*.egg-info", ".pytest_cache", ".ruff_cache", "bags",
                              "node_modules")


@pytest.fixture(scope="module")
def workspace(tmp_path_factory) -> Path:
    colcon = Path(sys.executable).with_name("colcon")
    if not colcon.exists():
        pytest.fail("colcon is not installed in the test environment (requirements.txt)")
    ws = tmp_path_factory.mktemp("colcon_ws")
    shutil.copytree(REPO, ws / "src" / PACKAGE, ignore=SKIP)
    result = subprocess.run([str(colcon), "build", "--base-paths", "src"], cwd=ws,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    return ws


def _sourced(ws: Path, command: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """Run ``command`` in bash after ``source install/setup.bash`` (as a ROS user would)."""
    env = dict(os.environ)
    env["AMENT_PREFIX_PATH"] = sys.prefix  # the ROS wheels' prefix (docs/DESIGN.md §5)
    return subprocess.run(["bash", "-c", f"source install/setup.bash && {command}"], cwd=ws,
                          env=env, capture_output=True, text=True, timeout=timeout)


def test_package_is_in_the_ament_index_with_its_share_files(workspace):
    script = (
        "from ament_index_python.packages import get_package_share_directory, "
        "get_package_prefix; from ament_index_python import get_resource; "
        f"print(get_package_prefix('{PACKAGE}')); print(get_package_share_directory('{PACKAGE}'));"
        f"print(get_resource('packages', '{PACKAGE}')[1])")
    result = _sourced(workspace, f"python -c \"{script}\"")
    assert result.returncode == 0, result.stderr
    prefix, share, _ = result.stdout.splitlines()
    assert Path(prefix) == workspace / "install" / PACKAGE
    share = Path(share)
    assert (share / "package.xml").is_file()
    for name in ["sim_node.yaml", "delay_node.yaml", "learner_node.yaml", "recorder_node.yaml",
                 "replay_node.yaml", "real_arm.yaml",
                 "foxglove_node.yaml", "fastdds_fast_discovery.xml"]:
        assert (share / "config" / name).is_file(), name
    for name in ["closed_loop.launch.py", "real_arm.launch.py"]:
        assert (share / "launch" / name).is_file(), name
    assert (share / "urdf" / "two_link_arm.urdf").is_file()
    # the mujoco plant's models
    for name in ["two_link_arm.xml", "vertical_two_link_arm.xml", "three_link_vertical_arm.xml",
                 "seven_joint_arm.xml"]:
        assert (share / "models" / name).is_file(), name
    found = _sourced(workspace, "python -c \"from delay_rl_ros.core.plants import models_dir; "
                                "print(models_dir())\"")
    assert Path(found.stdout.strip()) == share / "models", found.stderr
    assert (share / "urdf" / "two_link_arm_ros2_control.urdf").is_file()
    for layout in ["delay_rl_ros.foxglove.json", "delay_rl_ros.plotjuggler.xml"]:
        assert (share / "layouts" / layout).read_bytes() == (REPO / "layouts" / layout).read_bytes()


def test_the_package_finds_its_installed_parameter_files(workspace):
    """``graph.config_dir`` (every parameters file the CLI and the launch files pass) is the
    installed share/delay_rl_ros/config, found through the ament index; each file is keyed
    ``/**`` (any node name or namespace)."""
    script = ("from delay_rl_ros.graph import config_dir; import yaml; d = config_dir(); "
              "print(d); print(sorted({k for f in d.glob('*.yaml') "
              "for k in yaml.safe_load(f.read_text())}))")
    result = _sourced(workspace, f"cd / && python -c \"{script}\"")
    assert result.returncode == 0, result.stderr
    where, keys = result.stdout.splitlines()
    assert Path(where) == workspace / "install" / PACKAGE / "share" / PACKAGE / "config"
    assert keys == "['/**']"


def test_delay_rl_is_on_path_after_sourcing_the_workspace(workspace):
    result = _sourced(workspace, "cd / && command -v delay-rl && delay-rl --help")
    assert result.returncode == 0, result.stdout + result.stderr
    first = result.stdout.splitlines()[0]
    assert Path(first) == workspace / "install" / PACKAGE / "bin" / "delay-rl"
    assert "usage" in result.stdout.lower()


def test_the_ros2_control_urdf_declares_effort_commands_and_position_states():
    import xml.etree.ElementTree as ET

    from delay_rl_ros.core.envs.two_link_arm import TORQUE_LIMITS

    root = ET.parse(REPO / "urdf" / "two_link_arm_ros2_control.urdf").getroot()
    (control,) = root.findall("ros2_control")
    assert control.get("type") == "system" and control.find("hardware/plugin") is not None
    joints = control.findall("joint")
    assert [j.get("name") for j in joints] == ["joint1", "joint2"]
    for joint, limit in zip(joints, TORQUE_LIMITS, strict=True):
        (command,) = joint.findall("command_interface")
        assert command.get("name") == "effort"
        bounds = {p.get("name"): float(p.text) for p in command.findall("param")}
        assert bounds == {"min": -limit, "max": limit}
        states = [s.get("name") for s in joint.findall("state_interface")]
        assert states[:2] == ["position", "velocity"]
    kinds = {j.get("name"): j.get("type") for j in root.findall("joint")}
    assert kinds["joint1"] == kinds["joint2"] == "continuous"


@pytest.mark.parametrize("exe", EXECUTABLES)
def test_every_executable_is_where_ros2_run_looks_and_starts(workspace, exe):
    lookup = (f"python -c \"from ament_index_python.packages import get_package_prefix; "
              f"print(get_package_prefix('{PACKAGE}'))\"")
    prefix = Path(_sourced(workspace, lookup).stdout.strip())
    path = prefix / "lib" / PACKAGE / exe
    assert path.is_file() and os.access(path, os.X_OK), f"{path} missing or not executable"
    result = _sourced(workspace, f"{path} --help")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "usage" in result.stdout.lower()
