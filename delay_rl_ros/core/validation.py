"""Parameter checks shared by the core's configuration classes: one-line errors naming it."""

from __future__ import annotations

import math
from typing import Any


def finite_number(name: str, value: Any) -> float:
    """``value`` as a finite float (bools are rejected), else ValueError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"parameter '{name}' must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"parameter '{name}' must be finite, got {value!r}")
    return value


class EmptyList(list):
    """An empty list default of a known element type (``float`` or ``str``): a ROS parameter
    table cannot infer a type from ``[]``, so the node declares it typed but unset
    (``nodes.common.declare_parameters``); everywhere else it is just ``[]``."""

    def __init__(self, element: type) -> None:
        super().__init__()
        self.element = element

    @property
    def ros_type(self) -> str:
        return "STRING_ARRAY" if self.element is str else "DOUBLE_ARRAY"


FLOAT_LIST = EmptyList(float)
STRING_LIST = EmptyList(str)


def read_yaml(path, what: str):
    """The YAML document at ``path`` (safe loader: no code runs); a missing file or bad YAML is
    a one-line ValueError that starts with ``what`` (e.g. ``--params-file x.yaml``)."""
    from pathlib import Path

    import yaml

    try:
        return yaml.safe_load(Path(path).read_text())
    except OSError as exc:
        raise ValueError(f"{what}: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise ValueError(f"{what}: not valid YAML ({str(exc).splitlines()[0]})") from None
