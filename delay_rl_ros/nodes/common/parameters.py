"""A node's parameter table: declared once, typed, checked at start-up and at run time."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter

# ------------------------------------------------------------------------------- parameters

#: name → (default, description[, (low, high)]): a node's parameter table; the optional bounds
#: become the descriptor's FloatingPointRange/IntegerRange. A default may be a
#: ``Parameter.Type`` (e.g. ``STRING_ARRAY``) for a list parameter that is unset by default.
ParameterTable = Mapping[str, tuple[Any, str]]
#: name → check of a parameter that may change at run time: returns the value to use (e.g. the
#: float of an int) or raises ``ValueError`` with a one-line reason naming the parameter.
LiveChecks = Mapping[str, Callable[[Any], Any]]


def _wants_float(default: Any) -> bool:
    if isinstance(default, bool):
        return False
    if isinstance(default, float) or default is Parameter.Type.DOUBLE_ARRAY:
        return True
    return (isinstance(default, (list, tuple)) and bool(default)
            and all(isinstance(v, float) for v in default))


def coerce_float(default: Any, value: Any) -> Any:
    """An integer (or integer list) where ``default`` is a float (float list) → float(s).

    The one int → float rule of every node: ``-p alpha:=1`` (or ``alpha: 1`` in YAML, or
    ``ros2 param set ... alpha 1``) means 1.0, as learn-from-bag reads it. Anything else is
    returned unchanged (rclpy's type check or the node's checks then judge it).
    """
    if not _wants_float(default) or isinstance(value, bool):
        return value
    if isinstance(value, int):
        return float(value)
    if (isinstance(value, (list, tuple)) and value
            and all(isinstance(v, int) and not isinstance(v, bool) for v in value)):
        return [float(v) for v in value]
    return value


def _descriptor(description: str, default: Any, bounds: list, read_only: bool
                ) -> ParameterDescriptor:
    """The parameter's descriptor; its range, if any, is shown by ``ros2 param describe`` and
    enforced by rclpy at start and at run time."""
    descriptor = ParameterDescriptor(description=description, read_only=read_only)
    if bounds:
        low, high = bounds[0]
        if isinstance(default, int) and not isinstance(default, bool):
            descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high),
                                                     step=1)]
        else:
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(low), to_value=float(high), step=0.0)]
    return descriptor


def _declare(node: Node, name: str, default: Any, descriptor: ParameterDescriptor,
             override: Parameter | None) -> Any:
    """Declare one parameter; an integer override of a float one is declared as that float."""
    try:
        coerced = coerce_float(default, override.value) if override is not None else None
        if override is not None and coerced is not override.value:
            return node.declare_parameter(name, coerced, descriptor, ignore_override=True).value
        return node.declare_parameter(name, default, descriptor).value
    except ParameterException as exc:
        raise ValueError(f"parameter '{name}': {str(exc).splitlines()[0]}") from None


def _accept_live_sets(node: Node, table: ParameterTable, live: LiveChecks,
                      on_change: Callable[[dict[str, Any]], None] | None) -> None:
    """rclpy's three set-parameter callbacks: coerce ints, check the live ones, apply them."""
    def coerce_before_set(params: list[Parameter]) -> list[Parameter]:
        out = []
        for param in params:
            entry = table.get(param.name)
            value = coerce_float(entry[0], param.value) if entry is not None else param.value
            out.append(param if value is param.value else Parameter(param.name, value=value))
        return out

    accepted: dict[str, Any] = {}

    def check(params: list[Parameter]) -> SetParametersResult:
        accepted.clear()
        for param in params:
            if param.name not in live:
                continue  # read-only ones never get here (rclpy refuses them first)
            try:
                accepted[param.name] = live[param.name](param.value)
            except (ValueError, TypeError) as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def apply(params: list[Parameter]) -> None:
        changes = {p.name: accepted.get(p.name, p.value) for p in params if p.name in live}
        if changes:
            node.get_logger().info("set at run time: " + ", ".join(
                f"{k}={v}" for k, v in changes.items()))
            if on_change is not None:
                on_change(changes)

    node.add_pre_set_parameters_callback(coerce_before_set)
    node.add_on_set_parameters_callback(check)
    node.add_post_set_parameters_callback(apply)


def declare_parameters(node: Node, table: ParameterTable, live: LiveChecks | None = None,
                       on_change: Callable[[dict[str, Any]], None] | None = None
                       ) -> dict[str, Any]:
    """Declare every parameter of ``table`` on ``node``; their start-up values by name.

    * Types are static (inferred from the defaults); an integer given for a float parameter is
      taken as that float (``coerce_float``), at start-up and at run time.
    * Parameters named in ``live`` may be set at run time: every new value goes through the
      same check as at start-up (a failure refuses the whole set with the check's reason) and
      the accepted values are handed to ``on_change`` after rclpy stored them. All other
      parameters are declared ``read_only``: rclpy refuses to set them at run time, with a
      reason naming the parameter.
    * A declaration rclpy refuses (wrong type) raises ``ValueError`` naming the parameter, so
      ``run_node`` prints one line and exits 2.
    """
    live = dict(live or {})
    unknown = set(live) - set(table)
    if unknown:
        raise KeyError(f"live parameters not in the table: {sorted(unknown)}")
    overrides = getattr(node, "_parameter_overrides", {})  # -p / --params-file values
    values: dict[str, Any] = {}
    for name, (default, description, *bounds) in table.items():
        descriptor = _descriptor(description, default, bounds, read_only=name not in live)
        unset_list = getattr(default, "ros_type", None)  # core.validation.EmptyList
        if unset_list is not None:
            default = Parameter.Type[unset_list]
        value = _declare(node, name, default, descriptor, overrides.get(name))
        if name in live:
            value = live[name](value)
        values[name] = [] if value is None and unset_list is not None else value
    if live:
        _accept_live_sets(node, table, live, on_change)
    return values


def check_number(name: str, low: float = -math.inf, high: float = math.inf,
                 low_open: bool = False, high_open: bool = False) -> Callable[[Any], float]:
    """A live check: a finite number in the given interval (ints accepted), else ValueError."""
    def check(value: Any) -> float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        v = float(value) if ok else math.nan
        ok = ok and math.isfinite(v) and (v > low if low_open else v >= low) and (
            v < high if high_open else v <= high)
        if not ok:
            lo, hi = "(" if low_open else "[", ")" if high_open else "]"
            raise ValueError(f"parameter '{name}' must be a finite number in {lo}{low:g}, "
                             f"{high:g}{hi}, got {value!r}")
        return v
    return check


def check_bool(name: str) -> Callable[[Any], bool]:
    """A live check: a bool, else ValueError."""
    def check(value: Any) -> bool:
        if not isinstance(value, bool):
            raise ValueError(f"parameter '{name}' must be true or false, got {value!r}")
        return value
    return check
