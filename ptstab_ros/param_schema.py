# SPDX-License-Identifier: Apache-2.0
"""
The nodes' parameter schema (ptstab_ros/parameters.yaml), read and checked without ROS.

The file is the one source of every parameter of the controller, the plant and the recorder:
the nodes declare from it (descriptors: ptstab_ros.node_parameters), check values against it
at start-up and at run time, ``ptstab design/simulate --param`` checks against it, the design
parameters are read through it (ptstab_ros.core.params) and docs/parameters.md is generated
from it (ptstab_ros.param_docs).

Format: generate_parameter_library's YAML (its code generation is C++ and not used here), one
top-level section per node in :data:`NODES`, mapping each parameter name to

``type``
    bool, int, double, string, bool_array, int_array, double_array or string_array
``default_value``
    the default; none: the parameter is required. An empty array is declared without a
    value (rclpy cannot type an empty list) and reads as empty.
``description``
    one paragraph (``ros2 param describe`` shows it)
``read_only``
    true: set at start-up only (default false)
``validation``
    validator -> arguments (a list; a scalar or null is one or no argument), all of which
    must accept the value

Every other top-level key is a shared block: node sections merge it with YAML's merge key
(``controller: {<<: [*plant_model, *design], ...}``), so the nodes sharing a parameter hold
the one :class:`Parameter` built from its entry (``schema().node('plant')['A'] is
schema().node('controller')['A']``). A block that no node merges is an error, as is any
entry this module does not understand (a nested struct, an unknown type, field or validator,
a default that fails its own validation): :class:`SchemaError` names the entry.

Validators (generate_parameter_library's, with the same meaning):

``bounds<>: [lo, hi]``  lo <= value <= hi
``gt<>: [x]``, ``gt_eq<>: [x]``, ``lt<>: [x]``, ``lt_eq<>: [x]``  value >, >=, <, <= x
``one_of<>: [[a, b, ...]]``  value is one of them
``not_empty<>: []``  a string or array with at least one entry
``size_gt<>: [k]``, ``size_lt<>: [k]``, ``fixed_size<>: [k]``  len(value) > k, < k, == k

and one of this package's, named as generate_parameter_library names a custom validator (a
function name, no ``<>``):

``ptstab_ros::sentinel_or_gt_eq: [s, x]``  value == s (a sentinel meaning "automatic") or
value >= x

Besides the validators, a double (or each entry of a double_array) must be finite: ROS can
carry .nan and .inf, and no parameter here means anything with them. The comparison
validators give the parameter's range (:meth:`Parameter.bounds`, the FloatingPointRange or
IntegerRange of its descriptor): the intersection of their bounds, closed (an rclpy range is
inclusive; the strict ``gt<>``/``lt<>`` are checked here).

A refused value raises :class:`ParameterError` naming the parameter, what it must be and the
value: ``u_max must be > 0, got 0.0``; ``unknown mode 'fast'; expected one of: lockstep,
realtime``.
"""
from __future__ import annotations

from dataclasses import dataclass
import functools
from importlib import resources
import math
import numbers
from typing import Any, Callable, Mapping

__all__ = ['NODES', 'TYPES', 'VALIDATORS', 'Parameter', 'ParameterError', 'Schema',
           'SchemaError', 'Validator', 'load', 'parse', 'read_yaml', 'schema']

NODES = ('controller', 'plant', 'recorder')
TYPES = ('bool', 'int', 'double', 'string', 'bool_array', 'int_array', 'double_array',
         'string_array')
SCHEMA_FILE = 'parameters.yaml'
_FIELDS = ('type', 'default_value', 'description', 'read_only', 'validation')


class SchemaError(ValueError):
    """The schema file is malformed: names the file, the entry and what is wrong."""


class ParameterError(ValueError):
    """A value the schema refuses: names the parameter, what it must be and the value."""


def _number(x: Any) -> str:
    return f'{x:g}' if isinstance(x, float) else str(x)


@dataclass(frozen=True)
class _Rule:
    """One validator: arity, the types it applies to, test, what it expects, its bounds."""

    arity: int
    applies: tuple[str, ...]
    test: Callable[..., bool]
    expects: Callable[..., str]
    bounds: Callable[..., tuple[float, float]] | None = None


_NUMBERS = ('int', 'double')
_SIZED = ('string',) + tuple(t for t in TYPES if t.endswith('_array'))
_INF = math.inf
# name -> _Rule; expects(*args) completes "<name> must be ..." (sizes: "... must have ...").
VALIDATORS: dict[str, _Rule] = {
    'bounds<>': _Rule(2, _NUMBERS, lambda v, lo, hi: lo <= v <= hi,
                      lambda lo, hi: f'within [{_number(lo)}, {_number(hi)}]',
                      lambda lo, hi: (lo, hi)),
    'gt<>': _Rule(1, _NUMBERS, lambda v, x: v > x, lambda x: f'> {_number(x)}',
                  lambda x: (x, _INF)),
    'gt_eq<>': _Rule(1, _NUMBERS, lambda v, x: v >= x, lambda x: f'>= {_number(x)}',
                     lambda x: (x, _INF)),
    'lt<>': _Rule(1, _NUMBERS, lambda v, x: v < x, lambda x: f'< {_number(x)}',
                  lambda x: (-_INF, x)),
    'lt_eq<>': _Rule(1, _NUMBERS, lambda v, x: v <= x, lambda x: f'<= {_number(x)}',
                     lambda x: (-_INF, x)),
    'one_of<>': _Rule(1, ('int', 'double', 'string'), lambda v, values: v in values,
                      lambda values: 'one of: ' + ', '.join(map(str, values))),
    'not_empty<>': _Rule(0, _SIZED, lambda v: len(v) > 0, lambda: 'not empty'),
    'size_gt<>': _Rule(1, _SIZED, lambda v, k: len(v) > k, lambda k: f'more than {k} entries'),
    'size_lt<>': _Rule(1, _SIZED, lambda v, k: len(v) < k, lambda k: f'fewer than {k} entries'),
    'fixed_size<>': _Rule(1, _SIZED, lambda v, k: len(v) == k, lambda k: f'{k} entries'),
    'ptstab_ros::sentinel_or_gt_eq': _Rule(
        2, _NUMBERS, lambda v, s, x: v == s or v >= x,
        lambda s, x: f'{_number(s)} or >= {_number(x)}'),
}
_SIZES = ('size_gt<>', 'size_lt<>', 'fixed_size<>')


@dataclass(frozen=True)
class Validator:
    """One entry of a parameter's ``validation``: ``name`` (e.g. ``gt<>``) and its arguments."""

    name: str
    args: tuple[Any, ...]

    def accepts(self, value: Any) -> bool:
        return VALIDATORS[self.name].test(value, *self.args)

    def expects(self) -> str:
        """Return what the value must be, e.g. ``> 0``, ``one of: ball, ellipsoid, points``."""
        return VALIDATORS[self.name].expects(*self.args)

    def refusal(self, name: str, value: Any) -> str:
        if self.name == 'one_of<>':
            return f'unknown {name} {value!r}; expected one of: ' + ', '.join(
                map(str, self.args[0]))
        if self.name in _SIZES:
            return f'{name} must have {self.expects()}, got {len(value)}'
        if self.name == 'not_empty<>':
            return f'{name} must not be empty'
        return f'{name} must be {self.expects()}, got {value!r}'

    def bounds(self) -> tuple[float, float] | None:
        rule = VALIDATORS[self.name]
        return None if rule.bounds is None else rule.bounds(*self.args)


def _real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _scalar(kind: str, name: str, value: Any) -> Any:
    """Return `value` as a value of `kind` (an int as a double too); ParameterError if not."""
    if kind == 'bool':
        if isinstance(value, bool):
            return value
        raise ParameterError(f'{name} must be true or false, got {value!r}')
    if kind == 'string':
        if isinstance(value, str):
            return value
        raise ParameterError(f'{name} must be a string, got {value!r}')
    if kind == 'int':
        if _real(value) and float(value).is_integer():
            return int(value)
        raise ParameterError(f'{name} must be an integer, got {value!r}')
    if not _real(value):
        raise ParameterError(f'{name} must be a number, got {value!r}')
    value = float(value)
    if not math.isfinite(value):
        raise ParameterError(f'{name} must be finite, got {value}')
    return value


def _flat(value: Any) -> list[Any]:
    """Return the entries of a list, tuple or array, nested lists row-major."""
    if hasattr(value, 'tolist') and not isinstance(value, (list, tuple)):
        value = value.tolist()   # numpy arrays, array.array (rclpy's array values)
    out: list[Any] = []
    for item in value:
        if isinstance(item, (list, tuple)):
            out.extend(_flat(item))
        else:
            out.append(item)
    return out


@dataclass(frozen=True, eq=False)
class Parameter:
    """
    One schema entry: what a node declares and how a value is checked.

    ``default`` is None for a required parameter (no ``default_value``).
    """

    name: str
    kind: str
    description: str
    default: Any = None
    read_only: bool = False
    validators: tuple[Validator, ...] = ()

    @property
    def required(self) -> bool:
        return self.default is None

    @property
    def is_array(self) -> bool:
        return self.kind.endswith('_array')

    @property
    def element_type(self) -> str:
        return self.kind[:-len('_array')] if self.is_array else self.kind

    def coerce(self, value: Any) -> Any:
        """Return `value` as this parameter's type (lists for arrays), or ParameterError."""
        if not self.is_array:
            return _scalar(self.kind, self.name, value)
        kind = self.element_type
        if isinstance(value, (str, bytes, dict)) or not hasattr(value, '__iter__'):
            raise ParameterError(f'{self.name} must be a list of {kind} values, got {value!r}')
        out = []
        for i, item in enumerate(_flat(value)):
            try:
                out.append(_scalar(kind, self.name, item))
            except ParameterError:
                if kind == 'double' and _real(item):
                    raise ParameterError(f'{self.name} has a non-finite entry {float(item)} '
                                         f'(index {i})') from None
                raise ParameterError(f'{self.name} must be a list of {kind} values, got the '
                                     f'entry {item!r} (index {i})') from None
        return out

    def check(self, value: Any) -> Any:
        """Return `value` coerced and accepted by every validator; ParameterError if not."""
        value = self.coerce(value)
        for validator in self.validators:
            if not validator.accepts(value):
                raise ParameterError(validator.refusal(self.name, value))
        return value

    def bounds(self) -> tuple[float, float] | None:
        """Return the closed interval the comparison validators allow, None if there is none."""
        bounds = [b for b in (v.bounds() for v in self.validators) if b is not None]
        if not bounds:
            return None
        return max(lo for lo, _ in bounds), min(hi for _, hi in bounds)

    def expects(self) -> str:
        """Return what every validator expects, e.g. ``>= 0, < 1``; '' if there are none."""
        return ', '.join(v.expects() for v in self.validators)


@dataclass(frozen=True)
class Schema:
    """The parameters of each node, and the shared blocks they merge."""

    nodes: Mapping[str, Mapping[str, Parameter]]
    blocks: Mapping[str, Mapping[str, Parameter]]

    def node(self, name: str) -> Mapping[str, Parameter]:
        """Return the parameters node `name` declares (KeyError names the known nodes)."""
        try:
            return self.nodes[name]
        except KeyError:
            raise KeyError(f"no node {name!r} in the schema; nodes: {', '.join(self.nodes)}"
                           ) from None

    def block(self, name: str) -> Mapping[str, Parameter]:
        """Return the entries of shared block `name`."""
        try:
            return self.blocks[name]
        except KeyError:
            raise KeyError(f"no block {name!r} in the schema; blocks: {', '.join(self.blocks)}"
                           ) from None


def _validators(where: str, kind: str, raw: Any) -> tuple[Validator, ...]:
    if raw is None:
        return ()
    if not isinstance(raw, dict):
        raise SchemaError(f'{where}: validation must map validators to their arguments')
    out = []
    for name, args in raw.items():
        spec = VALIDATORS.get(name)
        if spec is None:
            raise SchemaError(f'{where}: unknown validator {name!r}; known: '
                              f"{', '.join(VALIDATORS)}")
        args = [] if args is None else args if isinstance(args, list) else [args]
        if len(args) != spec.arity:
            raise SchemaError(f'{where}: {name} takes {spec.arity} argument(s), got {args!r}')
        if kind not in spec.applies:
            raise SchemaError(f'{where}: {name} does not apply to type {kind}')
        if name == 'one_of<>' and not isinstance(args[0], list):
            raise SchemaError(f'{where}: one_of<> takes a list of values, got {args[0]!r}')
        if name != 'one_of<>' and not all(isinstance(a, numbers.Real) for a in args):
            raise SchemaError(f'{where}: {name} takes numbers, got {args!r}')
        out.append(Validator(name, tuple(args)))
    return tuple(out)


def _entry(where: str, name: str, raw: Any) -> Parameter:
    if not isinstance(raw, dict) or 'type' not in raw:
        raise SchemaError(f'{where}: an entry needs a type (nested structs are not supported)')
    unknown = sorted(set(raw) - set(_FIELDS))
    if unknown:
        raise SchemaError(f"{where}: unknown field(s) {', '.join(unknown)}; fields: "
                          f"{', '.join(_FIELDS)}")
    kind = raw['type']
    if kind not in TYPES:
        raise SchemaError(f"{where}: type {kind!r} is not one of: {', '.join(TYPES)}")
    description = raw.get('description')
    if not isinstance(description, str) or not description.strip():
        raise SchemaError(f'{where}: needs a description')
    read_only = raw.get('read_only', False)
    if not isinstance(read_only, bool):
        raise SchemaError(f'{where}: read_only must be true or false, got {read_only!r}')
    param = Parameter(name, kind, ' '.join(description.split()),
                      read_only=read_only,
                      validators=_validators(f'{where}.validation', kind, raw.get('validation')))
    if 'default_value' not in raw:
        return param
    default = raw['default_value']
    try:
        value = param.check(default)
    except ParameterError as exc:
        raise SchemaError(f'{where}: default_value {default!r} refused: {exc}') from None
    return Parameter(name, kind, param.description, value, read_only, param.validators)


def parse(data: Any, source: str = SCHEMA_FILE) -> Schema:
    """Return the Schema of a loaded YAML document (SchemaError names what is malformed)."""
    if not isinstance(data, dict):
        raise SchemaError(f'{source}: expected a mapping of node names to their parameters')
    built: dict[int, Parameter] = {}   # id(entry) -> Parameter: a merged entry is built once
    sections: dict[str, dict[str, Parameter]] = {}
    for section, entries in data.items():
        if not isinstance(entries, dict):
            raise SchemaError(f'{source}: {section} must map parameter names to entries')
        params = {}
        for name, raw in entries.items():
            if not isinstance(name, str) or not name.isidentifier():
                raise SchemaError(f'{source}: {section}: {name!r} is not a parameter name')
            key = id(raw)
            if key not in built:
                built[key] = _entry(f'{source}: {section}.{name}', name, raw)
            params[name] = built[key]
        sections[section] = params
    missing = [node for node in NODES if node not in sections]
    if missing:
        raise SchemaError(f"{source}: no section for node(s) {', '.join(missing)}")
    nodes = {node: sections[node] for node in NODES}
    used = {id(p) for params in nodes.values() for p in params.values()}
    blocks = {name: params for name, params in sections.items() if name not in NODES}
    for name, params in blocks.items():
        if not any(id(p) in used for p in params.values()):
            raise SchemaError(f'{source}: block {name} is merged into no node (<<: *{name})')
    return Schema(nodes, blocks)


def read_yaml(path: str, error: type[Exception], what: str = '') -> Any:
    """
    Return the YAML document in the file `path`.

    `error` (with ``what`` before the path in its message) when the file cannot be read or
    is not valid YAML.
    """
    import yaml
    try:
        with open(path, encoding='utf-8') as fh:
            return yaml.safe_load(fh)
    except OSError as exc:
        raise error(f'cannot read {what}{path}: {exc.strerror}') from exc
    except yaml.YAMLError as exc:
        raise error(f'{what}{path} is not valid YAML: {exc}') from exc


def load(path: str) -> Schema:
    """Return the Schema in the YAML file `path`."""
    return parse(read_yaml(path, SchemaError), path)


@functools.cache
def schema() -> Schema:
    """
    Return the package's schema, ptstab_ros/parameters.yaml.

    Package data: found the same way in the source tree, a wheel or a colcon install.
    """
    import yaml
    text = resources.files(__package__).joinpath(SCHEMA_FILE).read_text(encoding='utf-8')
    return parse(yaml.safe_load(text), SCHEMA_FILE)
