# SPDX-License-Identifier: Apache-2.0
"""
A node's parameters from the schema (ptstab_ros.param_schema), in rclpy.

:func:`descriptor` builds the ParameterDescriptor of a schema entry (``ros2 param describe``:
type, description, read-only, the range of its bounds, its validators as additional
constraints); :func:`declare` declares a node's section; :func:`read` returns the checked
values at start-up and :func:`check_changes` those of a set-parameters request at run time.
Refusals are :class:`~ptstab_ros.param_schema.ParameterError`, named by the schema.
"""
from __future__ import annotations

import array
from typing import Any, Iterable, Mapping

from ptstab_ros.param_schema import Parameter, ParameterError
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
)
from rclpy.exceptions import InvalidParameterValueException, ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter as RosParameter

__all__ = ['check_changes', 'declare', 'descriptor', 'parameter_value', 'read', 'ros_type_name']

_TYPES = {
    'bool': ParameterType.PARAMETER_BOOL,
    'int': ParameterType.PARAMETER_INTEGER,
    'double': ParameterType.PARAMETER_DOUBLE,
    'string': ParameterType.PARAMETER_STRING,
    'bool_array': ParameterType.PARAMETER_BOOL_ARRAY,
    'int_array': ParameterType.PARAMETER_INTEGER_ARRAY,
    'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY,
    'string_array': ParameterType.PARAMETER_STRING_ARRAY,
}
_INT64 = (-2 ** 63, 2 ** 63 - 1)


def ros_type_name(param: Parameter) -> str:
    """Return rclpy's name of the parameter's type (``DOUBLE``, ``INTEGER_ARRAY``, ...)."""
    return RosParameter.Type(_TYPES[param.kind]).name


def descriptor(param: Parameter, with_range: bool = True) -> ParameterDescriptor:
    """Return the ParameterDescriptor of a schema entry (its range: the bounds validators)."""
    desc = ParameterDescriptor(name=param.name, type=_TYPES[param.kind],
                               description=param.description, read_only=param.read_only,
                               additional_constraints=param.expects())
    bounds = param.bounds() if with_range else None
    if bounds is not None and param.kind == 'double':
        desc.floating_point_range = [FloatingPointRange(from_value=float(bounds[0]),
                                                        to_value=float(bounds[1]))]
    elif bounds is not None and param.kind == 'int':
        low, high = (int(max(bounds[0], _INT64[0])), int(min(bounds[1], _INT64[1])))
        desc.integer_range = [IntegerRange(from_value=low, to_value=high, step=1)]
    return desc


def parameter_value(param: RosParameter) -> Any:
    """Return an rclpy parameter's value, arrays as lists."""
    value = param.value
    return value.tolist() if isinstance(value, array.array) else value


def declare(node: Node, params: Mapping[str, Parameter]) -> None:
    """
    Declare every parameter of a node's schema section with its descriptor.

    A required parameter, and an array whose default is empty (rclpy cannot type an empty
    list), is declared by its type alone: it reads as unset until given. An override the
    descriptor's range refuses raises ParameterError with the schema's reason.
    """
    for param in params.values():
        default = (RosParameter.Type(_TYPES[param.kind])
                   if param.required or (param.is_array and not param.default)
                   else param.default)
        try:
            node.declare_parameter(param.name, default, descriptor(param))
        except InvalidParameterValueException:
            # rclpy refuses the override in words of its own, without the schema's: declare it
            # without the range to read the value, and refuse it by the schema.
            node.declare_parameter(param.name, default, descriptor(param, with_range=False))
            param.check(parameter_value(node.get_parameter(param.name)))
            raise


def read(node: Node, params: Mapping[str, Parameter]) -> dict[str, Any]:
    """
    Return the node's values of `params`, checked by the schema (a copy of the default if unset).

    ParameterError for a refused value or a required parameter that is unset.
    """
    out = {}
    for param in params.values():
        try:
            out[param.name] = param.check(parameter_value(node.get_parameter(param.name)))
        except ParameterUninitializedException:
            if param.required:
                raise ParameterError(f'{param.name} is required ({param.description})'
                                     ) from None
            out[param.name] = list(param.default) if param.is_array else param.default
    return out


def check_changes(changes: Iterable[RosParameter], params: Mapping[str, Parameter]
                  ) -> dict[str, Any]:
    """
    Return {name: checked value} of the parameters in a set request that `params` has.

    Others (rclpy's own, such as use_sim_time) are left out. ParameterError for the first
    value the schema refuses.
    """
    return {p.name: params[p.name].check(parameter_value(p)) for p in changes
            if p.name in params}
