"""Declarative ROS parameters: one schema per node, validated all-or-nothing.

In the spirit of PickNik's generate_parameter_library, in plain Python: each node lists
:class:`Param` entries (type from the default, description, unit, bounds, choices, read-only).
:class:`ParameterSet` declares them with a ``ParameterDescriptor`` (so ``ros2 param describe``
shows description and range), validates every set request in an
``add_on_set_parameters_callback`` (finite, in range, in choices, then a node-level
cross-check on the candidate values), rejects the whole request with a reason naming the
parameter and the bound if anything is wrong, and applies accepted values in an
``add_post_set_parameters_callback``. A rejected request changes nothing.
"""

import array
from dataclasses import dataclass
import math

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.parameter import Parameter


@dataclass(frozen=True)
class Param:
    """One parameter: name, default (its type is the parameter type) and documentation."""

    name: str
    default: object
    description: str
    unit: str = ''
    low: float = None
    high: float = None
    choices: tuple = None
    read_only: bool = False

    def descriptor(self):
        """The ParameterDescriptor shown by ``ros2 param describe``."""
        text = self.description + (f' [{self.unit}]' if self.unit else '')
        if self.choices:
            text += ' (one of: ' + ', '.join(map(str, self.choices)) + ')'
        # dynamic_typing: the type is checked by :meth:`check`, whose reason names the
        # parameter (rclpy's own "Wrong parameter type" and "Static parameter cannot be
        # undeclared" do not). rclpy refuses it for parameters declared by type alone.
        desc = ParameterDescriptor(description=text, read_only=self.read_only,
                                   dynamic_typing=not isinstance(self.default, Parameter.Type))
        if isinstance(self.default, float) and (self.low is not None or self.high is not None):
            desc.floating_point_range = [FloatingPointRange(
                from_value=float(-1e308 if self.low is None else self.low),
                to_value=float(1e308 if self.high is None else self.high), step=0.0)]
        elif (isinstance(self.default, int) and not isinstance(self.default, bool)
              and (self.low is not None or self.high is not None)):
            desc.integer_range = [IntegerRange(
                from_value=int(-2**62 if self.low is None else self.low),
                to_value=int(2**62 if self.high is None else self.high), step=1)]
        return desc

    def expected_type(self):
        """(python type, name) the value must have: that of the default."""
        d = self.default
        if isinstance(d, Parameter.Type):
            return list, {Parameter.Type.STRING_ARRAY: 'list of strings',
                          Parameter.Type.DOUBLE_ARRAY: 'list of doubles',
                          Parameter.Type.INTEGER_ARRAY: 'list of integers'}.get(d, 'list')
        return type(d), {bool: 'bool', int: 'integer', float: 'double', str: 'string',
                         list: 'list'}.get(type(d), type(d).__name__)

    def check(self, value):
        """Return None if ``value`` is acceptable, else a reason naming the bound."""
        kind, name = self.expected_type()
        if value is None and isinstance(self.default, Parameter.Type):
            return None                      # declared by type, not yet set
        if type(value) is not kind and not (
                kind is list and isinstance(value, (list, tuple, array.array))):
            return (f'{self.name} = {value!r} has the wrong type '
                    f'({type(value).__name__}); expected a {name}')
        if isinstance(value, float) and not math.isfinite(value):
            return f'{self.name} = {value} is not finite'
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if self.low is not None and value < self.low:
                return f'{self.name} = {value} is below its minimum {self.low}'
            if self.high is not None and value > self.high:
                return f'{self.name} = {value} is above its maximum {self.high}'
        if isinstance(value, (list, tuple)):
            for item in value:
                if isinstance(item, float) and not math.isfinite(item):
                    return f'{self.name} contains a non-finite value {item}'
        if self.choices is not None and value not in self.choices:
            return f'{self.name} = {value!r} is not one of {", ".join(map(str, self.choices))}'
        return None


def markdown_table(schema):
    """README table of a schema: name, default, unit, range, runtime or not, description."""
    rows = ['| parameter | default | unit | range | runtime | description |',
            '|---|---|---|---|---|---|']
    for p in schema:
        if p.choices:
            rng = ' / '.join(map(str, p.choices))
        elif p.low is not None or p.high is not None:
            rng = f'[{"" if p.low is None else p.low}, {"" if p.high is None else p.high}]'
        else:
            rng = ''
        default = '[]' if isinstance(p.default, Parameter.Type) else repr(p.default)
        rows.append(f'| `{p.name}` | `{default}` | {p.unit} | {rng} | '
                    f'{"no" if p.read_only else "yes"} | {p.description} |')
    return '\n'.join(rows)


class ParameterSet:
    """Declare a schema on a node and keep ``values`` in sync with accepted changes.

    ``validate(candidate)`` gets the full dict of values as they would be after the request
    and returns None or a reason (cross-parameter checks: minimum below maximum, a known soil
    profile...). ``on_change(changed)`` is called after a request was applied with the dict of
    changed names and values. ``rejections`` counts rejected requests.
    """

    def __init__(self, node, schema, validate=None, on_change=None):
        self._node = node
        self._schema = {p.name: p for p in schema}
        self._validate = validate
        self._on_change = on_change
        self.rejections = 0
        self.last_rejection = ''
        self.values = {}
        for p in schema:
            value = node.declare_parameter(p.name, p.default, p.descriptor()).value
            self.values[p.name] = value
        # Values from a params file or the command line are checked like any other request.
        reason = self._check({name: value for name, value in self.values.items()})
        if reason:
            raise ValueError(f'invalid parameter: {reason}')
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)

    def __getitem__(self, name):
        return self.values[name]

    def _check(self, changes):
        for name, value in changes.items():
            spec = self._schema.get(name)
            if spec is None:
                continue
            reason = spec.check(value)
            if reason:
                return reason
        if self._validate is not None:
            candidate = dict(self.values)
            candidate.update(changes)
            return self._validate(candidate)
        return None

    def _on_set(self, params):
        changes = {}
        for param in params:
            spec = self._schema.get(param.name)
            if spec is None:
                continue
            if spec.read_only:
                reason = f'{param.name} is read-only'
                break
            if param.type_ == Parameter.Type.NOT_SET:
                reason = f'{param.name} cannot be undeclared'
                break
            changes[param.name] = param.value
        else:
            reason = self._check(changes)
        if reason:
            self.rejections += 1
            self.last_rejection = reason
            self._node.get_logger().warning(f'rejected parameter change: {reason}')
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _post_set(self, params):
        changed = {p.name: p.value for p in params if p.name in self._schema}
        self.values.update(changed)
        if changed and self._on_change is not None:
            self._on_change(changed)
