"""Numbers and per-joint tuples from an arm description's YAML values: finite numbers or
``k*pi/n`` (YAML cannot spell π), lists of one per joint; errors one line naming the key."""

from __future__ import annotations

import math
import re
from typing import Any

from delay_rl_ros.core.validation import finite_number

_PI_TERM = re.compile(r"^\s*(-)?\s*(\d+(?:\.\d*)?)?\s*\*?\s*pi\s*(?:/\s*(\d+(?:\.\d*)?))?\s*$")


def parse_number(name: str, value: Any) -> float:
    """A finite number, or a string ``pi``, ``-pi``, ``2*pi``, ``pi/2``, ``-3pi/4`` (YAML
    cannot spell π); anything else is a one-line error naming ``name``."""
    if isinstance(value, str):
        match = _PI_TERM.match(value)
        if not match:
            raise ValueError(f"arm description '{name}': {value!r} is not a number "
                             "(or k*pi/n)")
        sign, factor, divisor = match.groups()
        v = (float(factor) if factor else 1.0) * math.pi / (float(divisor) if divisor else 1.0)
        return -v if sign else v
    return finite_number(name, value)


def value_tuple(name: str, values: Any, n: int | None, cast=float) -> tuple:
    """A list of ``n`` values (any number if None), each ``cast`` (float: ``parse_number``)."""
    if not isinstance(values, (list, tuple)):
        raise ValueError(f"arm description '{name}' must be a list, got {values!r}")
    if n is not None and len(values) != n:
        raise ValueError(f"arm description '{name}' must have {n} values (one per joint), "
                         f"got {len(values)}")
    if cast is float:
        return tuple(parse_number(name, v) for v in values)
    return tuple(cast(v) for v in values)


def pi_ranges(n: int) -> tuple[tuple[float, float], ...]:
    """[−π, π) for each of ``n`` joints: a continuous joint's position range."""
    return tuple((-math.pi, math.pi) for _ in range(n))
