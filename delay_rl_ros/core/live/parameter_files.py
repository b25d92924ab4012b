"""The learner parameters from files and command lines: a ``--params-file`` (a ROS parameters
YAML, as the node reads it), ``--param NAME=VALUE`` and ``--algorithm``; each value is typed by
``core.live.parameters``' table and the whole set validated there (``LearnerParameters``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from delay_rl_ros.core.live.parameters import LEARNER_DEFAULTS, LearnerParameters, coerce
from delay_rl_ros.core.validation import read_yaml


def coerce_parameter(name: str, value: Any) -> Any:
    """``value`` as the type of the parameter's default, in plain data (lists as lists)."""
    v = coerce(name, value)
    return list(v) if isinstance(v, tuple) else v


def command_line_overrides(algorithm: str | None, params: list[str]) -> dict[str, Any]:
    """The learner parameters a command line sets: ``--algorithm``/``--method`` and every
    ``--param NAME=VALUE`` (later ones win), checked as ``parse_override`` checks them."""
    overrides: dict[str, Any] = {"algorithm": algorithm} if algorithm else {}
    overrides.update(parse_override(item) for item in params)
    return overrides


def parse_override(text: str) -> tuple[str, Any]:
    """``NAME=VALUE`` (or ``NAME:=VALUE``; VALUE in YAML) → (name, value)."""
    sep = ":=" if ":=" in text else "="
    name, eq, value = text.partition(sep)
    name = name.strip()
    if not eq or not name:
        raise ValueError(f"--param {text!r}: expected NAME=VALUE")
    if name not in LEARNER_DEFAULTS:
        raise ValueError(f"--param {name}: not a learner_node parameter "
                         f"(known: {', '.join(LEARNER_DEFAULTS)})")
    try:
        parsed = yaml.safe_load(value)
    except yaml.YAMLError:
        parsed = value
    return name, coerce_parameter(name, parsed)


def _file_values(path: Path, node_name: str, warnings: list[str]) -> dict[str, Any]:
    """The learner parameters of a ROS parameters YAML (``/**`` then ``node_name``)."""
    data = read_yaml(path, f"--params-file {path}")
    if not isinstance(data, dict):
        raise ValueError(f"--params-file {path}: expected '<node name>: ros__parameters: {{...}}'")
    values: dict[str, Any] = {}
    found, foreign = False, []
    for sec in (data.get("/**"), data.get(node_name), data.get(f"/{node_name}")):
        section = sec.get("ros__parameters") if isinstance(sec, dict) else None
        if not isinstance(section, dict):
            continue
        found = True
        for name, value in section.items():
            if name == "use_sim_time":
                continue
            if name not in LEARNER_DEFAULTS:
                warnings.append(f"{path}: ignored '{name}' (not a learner_node parameter)")
                foreign.append(name)
                continue
            values[name] = coerce_parameter(name, value)
    if len(foreign) > len(values):  # a `/**` file of another node (sim_node's shares a few)
        listed = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
        raise ValueError(f"--params-file {path}: {len(foreign)} of its parameters ({listed}) "
                         f"are not learner_node parameters, {len(values)} are: another "
                         "node's file?")
    if not found:
        raise ValueError(f"--params-file {path}: no '{node_name}:' or '/**:' section with "
                         "ros__parameters")
    return values


def load_learner_parameters(params_file: str | Path | None = None,
                            overrides: dict[str, Any] | None = None,
                            node_name: str = "learner_node") -> tuple[dict[str, Any], list[str]]:
    """The learner's parameters: defaults < params file (``/**`` then ``node_name``) < overrides,
    validated (``LearnerParameters``) and returned as plain data, with the warnings (keys the
    node does not declare are ignored, as the node ignores them)."""
    warnings: list[str] = []
    values: dict[str, Any] = {}
    if params_file is not None:
        values |= _file_values(Path(params_file), node_name, warnings)
    for name, value in (overrides or {}).items():
        if name not in LEARNER_DEFAULTS:
            raise ValueError(f"learner parameter '{name}' does not exist")
        values[name] = coerce_parameter(name, value)
    return LearnerParameters.from_dict(values).as_dict(), warnings
