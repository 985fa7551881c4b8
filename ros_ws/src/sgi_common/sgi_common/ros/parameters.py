"""Declare a node's :class:`~sgi_common.params.ParamSpec` table, and refuse bad values.

:func:`declare` registers the spec check as an on-set callback BEFORE declaring, so a bad
start-up value (``-p name:=value`` or a YAML file) fails the declaration with the same
reason a later ``ros2 param set`` gets, and then returns the accepted start values.
:func:`on_set_check` adds a node's own cross-parameter rule on top (e.g. the controller's
"the condition is fixed while armed"). Bad values are refused with a reason that names the
parameter and the value, never clamped.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
import math
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from sgi_common.params import ParamSpec, ParamValueError, by_name, check

__all__ = ['declare', 'descriptor', 'on_set_check', 'refusal', 'start_overrides', 'values']

_ROS_TYPES = {
    bool: ParameterType.PARAMETER_BOOL,
    int: ParameterType.PARAMETER_INTEGER,
    float: ParameterType.PARAMETER_DOUBLE,
    str: ParameterType.PARAMETER_STRING,
}
_ROS_ARRAY_TYPES = {
    bool: ParameterType.PARAMETER_BOOL_ARRAY,
    int: ParameterType.PARAMETER_INTEGER_ARRAY,
    float: ParameterType.PARAMETER_DOUBLE_ARRAY,
    str: ParameterType.PARAMETER_STRING_ARRAY,
}


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ParameterDescriptor of ``spec``: type, description with the unit, read_only, and
    the range when both bounds are finite (ROS ranges are inclusive: an exclusive bound is
    refused by the spec check instead)."""
    text = spec.description + (f' [{spec.unit}]' if spec.unit else '')
    desc = ParameterDescriptor(name=spec.name, description=text, read_only=spec.read_only)
    constraints = spec.range_text()
    if constraints:
        desc.additional_constraints = constraints
    if spec.dynamic_typing:
        desc.dynamic_typing = True
        desc.type = ParameterType.PARAMETER_NOT_SET
        return desc
    item = spec.item_type
    kind = item if item is not None else spec.value_type
    desc.type = (_ROS_ARRAY_TYPES if item is not None else _ROS_TYPES)[kind]
    low, high = spec.min_value, spec.max_value
    if item is None and spec.choices is None and low is not None and high is not None \
            and math.isfinite(low) and math.isfinite(high):
        if kind is float:
            desc.floating_point_range = [FloatingPointRange(
                from_value=float(low), to_value=float(high), step=0.0)]
        elif kind is int:
            desc.integer_range = [IntegerRange(from_value=int(low), to_value=int(high),
                                               step=1)]
    return desc


def refusal(specs: Mapping[str, ParamSpec], params: Sequence[Parameter]) -> str | None:
    """Why ``params`` cannot all be set (every refused one, ``; ``-joined), or None."""
    reasons = []
    for param in params:
        spec = specs.get(param.name)
        if spec is None:
            continue  # not ours (e.g. use_sim_time): rclpy handles it
        try:
            check(spec, param.value)
        except ParamValueError as error:
            reasons.append(str(error))
    return '; '.join(reasons) if reasons else None


def _spec_callback(table: Mapping[str, ParamSpec]
                   ) -> Callable[[list[Parameter]], SetParametersResult]:
    def on_set(params: list[Parameter]) -> SetParametersResult:
        reason = refusal(table, params)
        if reason is not None:
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    return on_set


def declare(node: Node, specs: Sequence[ParamSpec]) -> dict[str, Any]:
    """Declare every spec on ``node`` and return the accepted start values by name.

    A bad start-up value raises :class:`~sgi_common.params.ParamValueError` (name, value,
    reason), also when rclpy's own type or range check caught it first.
    """
    table = by_name(specs)
    node.add_on_set_parameters_callback(_spec_callback(table))
    for spec in specs:
        try:
            node.declare_parameter(spec.name, spec.default, descriptor(spec))
        except (InvalidParameterValueException, InvalidParameterTypeException) as error:
            given = _override(node, spec.name)
            try:
                check(spec, given)
            except ParamValueError as refused:
                raise refused from error
            # Our check accepts it but rclpy does not (e.g. an int for a double).
            raise ParamValueError(spec.name, given, str(error)) from error
    return {spec.name: check(spec, node.get_parameter(spec.name).value) for spec in specs}


def _override(node: Node, name: str) -> object:
    # rclpy keeps the -p / YAML overrides privately; the refused value is among them.
    override = getattr(node, '_parameter_overrides', {}).get(name)
    return None if override is None else override.value


def start_overrides(node: Node) -> frozenset[str]:
    """The names of the parameters given to ``node`` at start-up (``-p name:=value`` or a
    parameter file), declared or not: e.g. to refuse a removed parameter with a reason
    instead of ignoring it."""
    return frozenset(getattr(node, '_parameter_overrides', {}))


def values(node: Node, specs: Sequence[ParamSpec]) -> dict[str, Any]:
    """The current values of ``specs`` on ``node``, as the specs accept them."""
    return {spec.name: check(spec, node.get_parameter(spec.name).value) for spec in specs}


def on_set_check(node: Node, specs: Sequence[ParamSpec],
                 callback: Callable[[dict[str, Any]], str | None]) -> None:
    """Refuse a set unless every spec'd value passes its check AND ``callback`` agrees.

    ``callback`` gets the accepted changes ``{name: value}`` (only names in ``specs``;
    others such as ``use_sim_time`` pass through) and returns the reason to refuse, or None
    to accept. It is called only when the spec checks pass, so it may apply the changes.
    """
    table = by_name(specs)

    def on_set(params: list[Parameter]) -> SetParametersResult:
        changes: dict[str, Any] = {}
        reasons = []
        for param in params:
            spec = table.get(param.name)
            if spec is None:
                continue
            try:
                changes[param.name] = check(spec, param.value)
            except ParamValueError as error:
                reasons.append(str(error))
        if reasons:
            return SetParametersResult(successful=False, reason='; '.join(reasons))
        if changes:
            reason = callback(changes)
            if reason is not None:
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)
