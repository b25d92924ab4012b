"""No module over 400 lines unless its top says why; no function over 60 lines unless its
docstring says why (issue 27, item 3).

"Says why" is a sentence starting "Long because" in the module docstring or in the function's
docstring. Lengths are source lines: a module's whole file, a function from ``def`` to its last
line (nested functions count on their own too).
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "delay_rl_ros"
MAX_MODULE_LINES = 400
MAX_FUNCTION_LINES = 60
REASON = "Long because"

def shape_offenders(package: Path = PACKAGE, root: Path = ROOT) -> list[str]:
    """Every module and function under ``package`` over its limit without a reason, as
    ``path[:line] name (n lines)``, skipping the excused files."""
    found = []
    for path in sorted(package.rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        source = path.read_text()
        tree = ast.parse(source, rel)
        lines = len(source.splitlines())
        if lines > MAX_MODULE_LINES and REASON not in (ast.get_docstring(tree) or ""):
            found.append(f"{rel}: module ({lines} lines)")
        for node in ast.walk(tree):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            length = node.end_lineno - node.lineno + 1
            if length > MAX_FUNCTION_LINES and REASON not in (ast.get_docstring(node) or ""):
                found.append(f"{rel}:{node.lineno} {node.name} ({length} lines)")
    return found


def test_long_modules_and_functions_say_why():
    offenders = shape_offenders()
    assert not offenders, (
        f"over {MAX_MODULE_LINES} lines (module) or {MAX_FUNCTION_LINES} (function) without "
        f"'{REASON} …' in the docstring: split it by idea, or say why it is one piece:\n  "
        + "\n  ".join(offenders))


def test_the_check_sees_a_long_function_and_its_reason(tmp_path):
    package = tmp_path / "delay_rl_ros"
    package.mkdir()
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES))
    (package / "bare.py").write_text(f"def long():\n{body}\n")
    (package / "said.py").write_text(
        f'def long():\n    """Long because a test needs it."""\n{body}\n')
    (package / "big.py").write_text("\n" * MAX_MODULE_LINES + "x = 1\n")
    assert shape_offenders(package, tmp_path) == [
        "delay_rl_ros/bare.py:1 long (61 lines)", "delay_rl_ros/big.py: module (401 lines)"]
