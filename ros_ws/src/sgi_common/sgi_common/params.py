"""Node parameters as plain data: ONE spec type, one check, one documentation table.

Every node of the graph describes its ROS parameters as a tuple of :class:`ParamSpec`. The
same table feeds the declarations and descriptors (``sgi_common.ros.parameters``), the check
of every start-up value and every later change (:func:`check`), the shipped
``config/<node>.yaml`` (tests compare them with :func:`defaults`) and the parameter tables of
``docs/interfaces/<node>.md`` (:func:`markdown_table`). ROS-free, so the checks are
unit-tested without a graph.

Types follow the default: ``bool``, ``int``, ``float``, ``str`` or a list of one of them
(the element type is that of the first default element; an empty list default needs
``element_type``). A float parameter accepts an int value (as ROS YAML writes ``1`` for
``1.0``) and stores it as float. Bad values are refused with a reason that names the
parameter and the value; nothing is clamped.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
import math
from typing import Any

from sgi_common.errors import SgiError

__all__ = ['ParamSpec', 'ParamValueError', 'by_name', 'check', 'check_all', 'defaults',
           'markdown_table', 'type_name']

#: What a parameter can hold (the ROS parameter types this project uses).
ParamValue = bool | int | float | str | list
_SCALARS = (bool, int, float, str)


class ParamValueError(SgiError, ValueError):
    """A parameter value is refused; ``name``, ``value`` and ``reason`` say which and why."""

    def __init__(self, name: str, value: object, reason: str) -> None:
        self.name = name
        self.value = value
        self.reason = reason
        super().__init__(f'{name}={value!r}: {reason}')


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """One ROS parameter of a node.

    Attributes:
        name: the parameter name (dots for groups, e.g. ``autonomous.duty``).
        default: the value when none is given; its type is the parameter's type.
        description: what it does, in a sentence (the unit goes in ``unit``).
        unit: SI unit of the value, e.g. ``'s'``, ``'rad/s'``, ``'deg/s'``, ``'m'``,
            ``'samples'``; ``''`` when it has none.
        min_value: lower bound for numbers (each element for lists), inclusive unless
            ``min_exclusive``; None: unbounded.
        max_value: upper bound, inclusive unless ``max_exclusive``; None: unbounded.
        min_exclusive: the lower bound itself is refused.
        max_exclusive: the upper bound itself is refused.
        choices: the only values accepted (strings or numbers), or None.
        read_only: fixed once the node runs (ParameterDescriptor.read_only).
        length: required number of elements of a list parameter, or None (any).
        element_type: element type of a list parameter whose default is empty.
        dynamic_typing: the node also accepts other ROS types (``convert`` maps them), e.g.
            ``mode: on`` which YAML 1.1 reads as a bool.
        convert: maps a raw value to the parameter's type before the checks (with
            ``dynamic_typing``), or None.
        validator: an extra check after type, range and choices: returns the reason the
            value is refused, or None if it is fine.
    """

    name: str
    default: ParamValue
    description: str
    unit: str = ''
    min_value: float | None = None
    max_value: float | None = None
    min_exclusive: bool = False
    max_exclusive: bool = False
    choices: tuple[Any, ...] | None = None
    read_only: bool = False
    length: int | None = None
    element_type: type | None = None
    dynamic_typing: bool = False
    convert: Callable[[Any], Any] | None = None
    validator: Callable[[Any], str | None] | None = None

    def __post_init__(self) -> None:
        # A table error is a programming error: fail at import with the spec's name.
        if isinstance(self.default, list):
            kind = self.item_type
            if kind is None:
                raise TypeError(f'{self.name}: an empty list default needs element_type')
            if any(not _is_type(item, kind) for item in self.default):
                raise TypeError(f'{self.name}: default elements must all be {kind.__name__}')
        elif not isinstance(self.default, _SCALARS):
            raise TypeError(f'{self.name}: default {self.default!r} is not a parameter type')
        if (self.min_value is not None and self.max_value is not None
                and self.min_value > self.max_value):
            raise TypeError(f'{self.name}: min_value {self.min_value} > max_value '
                            f'{self.max_value}')
        if self.choices is not None and not self.choices:
            raise TypeError(f'{self.name}: choices must not be empty')

    @property
    def value_type(self) -> type:
        """The Python type of the value: bool, int, float, str or list."""
        return type(self.default)

    @property
    def item_type(self) -> type | None:
        """For a list parameter, the element type; None for scalars."""
        if not isinstance(self.default, list):
            return None
        if self.element_type is not None:
            return self.element_type
        return type(self.default[0]) if self.default else None

    @property
    def is_numeric(self) -> bool:
        kind = self.item_type or self.value_type
        return kind in (int, float)

    def range_text(self) -> str:
        """The accepted range or choices as text, e.g. ``0 < x <= 1``, ``off | on``; '' none."""
        if self.choices is not None:
            return ' | '.join(_format(c) for c in self.choices)
        low, high = self.min_value, self.max_value
        if low is None and high is None:
            return ''
        lo_op = '<' if self.min_exclusive else '<='
        hi_op = '<' if self.max_exclusive else '<='
        if low is not None and high is not None:
            return f'{_format(low)} {lo_op} x {hi_op} {_format(high)}'
        if low is not None:
            return f'x {">" if self.min_exclusive else ">="} {_format(low)}'
        return f'x {hi_op} {_format(high)}'


def _is_type(value: object, kind: type) -> bool:
    if kind is bool:
        return isinstance(value, bool)
    if kind is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if kind is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    return isinstance(value, kind)


def type_name(spec: ParamSpec) -> str:
    """The ROS type of ``spec`` as the docs name it: bool, int, double, string, double[], ..."""
    names = {bool: 'bool', int: 'int', float: 'double', str: 'string'}
    item = spec.item_type
    if item is not None:
        return names[item] + '[]'
    return names[spec.value_type]


def _format(value: object) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return f'{value:g}'
    if isinstance(value, str):
        return value if value else "''"
    if isinstance(value, list):
        return '[' + ', '.join(_format(v) for v in value) + ']'
    return str(value)


def _wrong_type(kind: type, value: object, item: type | None = None) -> str:
    wanted = f'list of {item.__name__}' if item is not None else kind.__name__
    return f'must be a {wanted} (got type {type(value).__name__})'


def _format_default(value: object) -> str:
    # A float default as written in the YAML files (70.0, not 70): the type shows.
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list):
        return '[' + ', '.join(_format_default(v) for v in value) + ']'
    return _format(value)


def _check_number(spec: ParamSpec, value: object, kind: type, shown: object) -> int | float:
    """``value`` as ``kind`` if within the bounds, else ParamValueError (``shown``: the value
    as the caller gave it, for the message)."""
    if not _is_type(value, kind):
        raise ParamValueError(spec.name, shown, _wrong_type(kind, value))
    number = float(value) if kind is float else value
    if kind is float and not math.isfinite(number):
        raise ParamValueError(spec.name, shown, 'must be a finite number')
    low, high = spec.min_value, spec.max_value
    too_low = low is not None and (number <= low if spec.min_exclusive else number < low)
    too_high = high is not None and (number >= high if spec.max_exclusive else number > high)
    if too_low or too_high:
        unit = f' {spec.unit}' if spec.unit else ''
        raise ParamValueError(spec.name, shown, f'must be {spec.range_text()}{unit}')
    return number


def check(spec: ParamSpec, value: object) -> Any:
    """Return ``value`` as ``spec`` accepts it (floats as float), or raise ParamValueError."""
    raw = value
    if spec.convert is not None:
        value = spec.convert(value)
    item = spec.item_type
    if item is not None:
        if not isinstance(value, (list, tuple)):
            raise ParamValueError(spec.name, raw, _wrong_type(list, value, item))
        if spec.length is not None and len(value) != spec.length:
            raise ParamValueError(spec.name, raw, f'needs {spec.length} elements')
        if item in (int, float):
            accepted: Any = [_check_number(spec, v, item, raw) for v in value]
        else:
            wrong = [v for v in value if not _is_type(v, item)]
            if wrong:
                raise ParamValueError(spec.name, raw, _wrong_type(item, wrong[0]))
            accepted = list(value)
    elif spec.is_numeric:
        accepted = _check_number(spec, value, spec.value_type, raw)
    else:
        if not _is_type(value, spec.value_type):
            raise ParamValueError(spec.name, raw, _wrong_type(spec.value_type, value))
        accepted = value
    if spec.choices is not None:
        values = accepted if item is not None else [accepted]
        for v in values:
            if v not in spec.choices:
                raise ParamValueError(spec.name, raw, f'must be one of {spec.range_text()}')
    if spec.validator is not None:
        reason = spec.validator(accepted)
        if reason is not None:
            raise ParamValueError(spec.name, raw, reason)
    return accepted


def by_name(specs: Iterable[ParamSpec]) -> dict[str, ParamSpec]:
    """``{name: spec}``; raises ValueError on a duplicate name."""
    table: dict[str, ParamSpec] = {}
    for spec in specs:
        if spec.name in table:
            raise ValueError(f'parameter {spec.name!r} is specified twice')
        table[spec.name] = spec
    return table


def defaults(specs: Iterable[ParamSpec]) -> dict[str, Any]:
    """``{name: default}`` of every spec (what ``config/<node>.yaml`` must hold)."""
    return {spec.name: spec.default for spec in specs}


def check_all(specs: Sequence[ParamSpec], values: Mapping[str, object]) -> dict[str, Any]:
    """Check each value of ``values`` whose name is in ``specs`` (others are passed through:
    e.g. ``use_sim_time`` belongs to rclpy). Returns the accepted values; raises the first
    ParamValueError."""
    table = by_name(specs)
    return {name: check(table[name], value) if name in table else value
            for name, value in values.items()}


def _cell(text: str) -> str:
    return text.replace('|', '\\|').replace('\n', ' ')


def markdown_table(specs: Iterable[ParamSpec]) -> str:
    """The parameter table of a node page: name, type, default, unit, range, description.

    Read-only parameters say so in the description. Ends with a newline.
    """
    lines = ['| name | type | default | unit | range / choices | description |',
             '|---|---|---|---|---|---|']
    for spec in specs:
        default = _format_default(spec.default)
        description = spec.description + (' (read-only)' if spec.read_only else '')
        lines.append(f'| `{spec.name}` | {type_name(spec)} | `{_cell(default)}` | '
                     f'{_cell(spec.unit)} | {_cell(spec.range_text())} | '
                     f'{_cell(description)} |')
    return '\n'.join(lines) + '\n'
