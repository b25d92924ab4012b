"""The benchmarks and bringup start and watch nodes through the product's helpers
(``processes``, ``graph``, ``bringup.node_processes``, ``bringup.probe``), not their own rclpy
code: only the modules below import rclpy, each for the reason given (issue 27, item 4)."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "delay_rl_ros"
SCANNED = ("bench", "bringup")

ALLOWED = {
    "bringup/probe.py": "the product's probe: an rclpy node in the driver process, by nature",
    "bench/in_process.py": "builds node classes in the benchmark's process to time a callback "
                           "(bench live) or feed it bad input and parameters (bench reliability)",
    "bench/speed/sim_node.py": "its baseline is what is measured: a plain rclpy node publishing "
                               "from create_timer",
}


def rclpy_imports(path: Path) -> list[int]:
    """The lines of ``path`` that import rclpy or one of its modules."""
    lines = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            names = [node.module or ""]
        else:
            continue
        if any(n == "rclpy" or n.startswith("rclpy.") for n in names):
            lines.append(node.lineno)
    return lines


def modules() -> dict[str, Path]:
    return {p.relative_to(PACKAGE).as_posix(): p
            for folder in SCANNED for p in sorted((PACKAGE / folder).rglob("*.py"))}


def test_only_the_listed_bench_and_bringup_modules_import_rclpy():
    found = {name: lines for name, path in modules().items() if (lines := rclpy_imports(path))}
    unexpected = {name: lines for name, lines in found.items() if name not in ALLOWED}
    assert not unexpected, (
        f"these modules import rclpy (file: lines) {unexpected}: start nodes with "
        "bringup.node_processes / processes.spawn and watch them with bringup.probe.ProbeNode, "
        "or, if the module must build a node in-process, add it to ALLOWED with the reason")


def test_every_listed_module_still_imports_rclpy():
    stale = [name for name in ALLOWED
             if name not in modules() or not rclpy_imports(modules()[name])]
    assert not stale, f"listed in ALLOWED but no longer importing rclpy: {stale}"


def test_the_scan_sees_every_form_of_import(tmp_path):
    src = tmp_path / "m.py"
    src.write_text("import os\nimport rclpy\nfrom rclpy.node import Node\n"
                   "def f():\n    import rclpy.qos as q\n    from rclpyx import y\n"
                   "from . import rclpy\n")
    assert rclpy_imports(src) == [2, 3, 5]
