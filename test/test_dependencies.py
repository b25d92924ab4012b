"""The declared dependencies match the imports: package.xml (rosdep, colcon), setup.py's
``install_requires`` (what importing the package needs) and requirements.txt (the pinned venv).

The imports are read from the source with ``ast``, so a new ``import x`` anywhere in the
package, the launch file or the tests fails here until ``x`` is declared (and a dependency
nothing imports any more fails until it is removed)."""

from __future__ import annotations

import ast
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PRODUCT = [*sorted((REPO / "delay_rl_ros").rglob("*.py")), *sorted((REPO / "launch").glob("*.py"))]
TESTS = sorted((REPO / "test").glob("*.py"))

# import name -> (package.xml key, pip distribution). Key None: no rosdep key (pip only, named
# in package.xml's comment); distribution None: a ROS package (from ROS, not from PyPI on a ROS
# machine; here the ros-jazzy-* wheels provide it).
DEPENDENCIES = {
    "rclpy": ("rclpy", None),
    "builtin_interfaces": ("builtin_interfaces", None),
    "sensor_msgs": ("sensor_msgs", None),
    "std_msgs": ("std_msgs", None),
    "std_srvs": ("std_srvs", None),
    "diagnostic_msgs": ("diagnostic_msgs", None),
    "rosgraph_msgs": ("rosgraph_msgs", None),
    "rcl_interfaces": ("rcl_interfaces", None),
    "ament_index_python": ("ament_index_python", None),
    "launch": ("launch", None),
    "launch_ros": ("launch_ros", None),
    "numpy": ("python3-numpy", "numpy"),
    "numba": ("python3-numba", "numba"),
    "scipy": ("python3-scipy", "scipy"),
    "yaml": ("python3-yaml", "PyYAML"),
    "matplotlib": ("python3-matplotlib", "matplotlib"),
    "tqdm": ("python3-tqdm", "tqdm"),
    "psutil": ("python3-psutil", "psutil"),
    "zstandard": ("python3-zstandard", "zstandard"),
    "lz4": ("python3-lz4", "lz4"),
    "pytest": ("python3-pytest", "pytest"),
    "hypothesis": ("python3-hypothesis", "hypothesis"),
    "mcap": (None, "mcap"),
    "mcap_ros2": (None, "mcap-ros2-support"),
    "gymnasium": (None, "gymnasium"),
    "rosbags": (None, "rosbags"),
    "ray": (None, "ray"),
    "mujoco": (None, "mujoco"),
}
# package.xml entries no module imports, and why they are there.
NOT_IMPORTED = {
    "ament_python": "the build type",
    "ros2launch": "`ros2 launch` itself, which runs launch/closed_loop.launch.py",
    "python3-lz4": "the mcap package imports it to read lz4-compressed chunks (rosbag2's option)",
}
# the package itself and the test folder's own modules (helpers, fixtures shared between tests)
LOCAL = {"delay_rl_ros"} | {path.stem for path in TESTS}


def _imports(files: list[Path], module_level_only: bool = False,
             root: Path = REPO) -> dict[str, set[str]]:
    """Third-party top-level module name -> the files importing it."""
    found: dict[str, set[str]] = {}
    for path in files:
        tree = ast.parse(path.read_text(), str(path))
        nodes = tree.body if module_level_only else ast.walk(tree)
        for node in nodes:
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                if top not in sys.stdlib_module_names and top not in LOCAL:
                    found.setdefault(top, set()).add(str(path.relative_to(root)))
    return found


def _package_xml() -> tuple[dict[str, set[str]], str]:
    """Dependency tag -> keys, and the file's comments (where the pip-only ones are named)."""
    text = (REPO / "package.xml").read_text()
    tags: dict[str, set[str]] = {}
    for element in ET.fromstring(text):
        if element.tag.endswith("depend"):
            tags.setdefault(element.tag, set()).add(element.text.strip())
    return tags, " ".join(re.findall(r"<!--(.*?)-->", text, re.S))


def _install_requires() -> set[str]:
    tree = ast.parse((REPO / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.keyword) and node.arg == "install_requires":
            return {ast.literal_eval(element) for element in node.value.elts}
    raise AssertionError("setup.py has no install_requires")


def _pinned() -> dict[str, str]:
    pins = {}
    for line in (REPO / "requirements.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, _, version = line.partition("==")
            assert version, f"requirements.txt: {line!r} is not pinned with =="
            pins[name.lower()] = version
    return pins


def _unknown(imports: dict[str, set[str]]) -> list[str]:
    return [f"{name} (imported by {sorted(files)[0]})" for name, files in sorted(imports.items())
            if name not in DEPENDENCIES]


def test_every_import_of_the_package_is_a_declared_run_dependency():
    imports = _imports(PRODUCT)
    assert not _unknown(imports), f"add to DEPENDENCIES and declare: {_unknown(imports)}"
    tags, comments = _package_xml()
    run = tags.get("depend", set()) | tags.get("exec_depend", set())
    pins = _pinned()
    for name in imports:
        key, dist = DEPENDENCIES[name]
        if key is None:
            assert dist in comments, f"package.xml's comment should name pip-only {dist}"
        else:
            assert key in run, f"package.xml: <exec_depend>{key}</exec_depend> ({name})"
        if dist is not None:
            assert dist.lower() in pins, f"requirements.txt should pin {dist} ({name})"


def test_what_importing_the_package_needs_is_in_install_requires():
    required = {name.lower() for name in _install_requires()}
    for name, files in _imports(PRODUCT, module_level_only=True).items():
        dist = DEPENDENCIES[name][1]
        if dist is not None:
            assert dist.lower() in required, (
                f"setup.py install_requires lacks {dist}: {sorted(files)[0]} imports {name} "
                "at import time")


def test_every_import_of_the_tests_is_declared():
    imports = _imports(TESTS)
    assert not _unknown(imports), f"add to DEPENDENCIES and declare: {_unknown(imports)}"
    tags, comments = _package_xml()
    declared = set().union(*tags.values())
    pins = _pinned()
    for name in imports:
        key, dist = DEPENDENCIES[name]
        assert key in declared if key else dist in comments, f"package.xml lacks {name}"
        if dist is not None:
            assert dist.lower() in pins, f"requirements.txt should pin {dist} ({name})"


def test_package_xml_declares_nothing_that_is_not_imported():
    used = {DEPENDENCIES[name][0] for name in _imports(PRODUCT) | _imports(TESTS)
            if name in DEPENDENCIES}
    tags, _ = _package_xml()
    for tag, keys in tags.items():
        for key in keys:
            assert key in used or key in NOT_IMPORTED, f"package.xml <{tag}>{key}: nothing uses it"


def test_the_checks_see_imports_inside_functions_and_at_module_level(tmp_path):
    source = tmp_path / "m.py"
    source.write_text("import numpy\n\ndef f():\n    from mcap.reader import x\n    import json\n")
    assert set(_imports([source], root=tmp_path)) == {"numpy", "mcap"}
    assert set(_imports([source], module_level_only=True, root=tmp_path)) == {"numpy"}
