# Copyright 2026 ff_snap_ros maintainers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.


"""
Declarative parameter tables: one per node, each parameter written once.

A :class:`Param` row holds a parameter's name, typed default, description
(with units), range and whether it is read-only.  A node's
:class:`ParameterTable` generates its ``declare_parameter`` calls
(:meth:`ParameterTable.declare`), checks what bringup sends it
(:meth:`ParameterTable.check`), writes ``--params-file`` YAML
(:meth:`ParameterTable.yaml`) and the docs table
(:meth:`ParameterTable.markdown`, ``docs/parameters.md``).

Groups generated from a core dataclass (:func:`dataclass_group`) -- the
plant model, the plant options, the controller design -- also convert an
object to parameter values and back, so the offline experiment and the
nodes build the same objects from the same fields.

A default may depend on parameters declared before it (a callable of the
values so far): per-joint lists default to one entry per joint, and
feedforward's theta to the physical theta of its model, so no parameter is
ever left unset or empty (``ros2 param get`` and ``dump`` show every value
in use).
"""

from dataclasses import dataclass, fields as dc_fields
import math

from ff_snap_ros.core.errors import ConfigurationError

__all__ = ['Param', 'ParameterTable', 'dataclass_group', 'per_joint_list',
           'plant_model_group']

_SCALARS = (bool, int, float, str)
_INT_MAX = 2 ** 63 - 1


@dataclass(frozen=True)
class Param:
    """
    One parameter.

    Attributes
    ----------
    name : str
        Parameter name (dots for groups: ``model.m``).
    default : object or callable
        Typed default (bool, int, float, str, or a list), or a function of
        the values declared before it returning one.
    description : str
        For ``ros2 param describe``, with units.
    kind : type
        Value type; for a list, the element type.
    array : bool
        A list parameter.
    low, high : float
        Inclusive range of a numeric value (of each element of a list).
    read_only : bool
        True where a change at run time makes no sense.
    default_text : str
        How the docs show a computed default.
    if_empty : str
        What a list given empty (``[]``) in a params file means: None,
        refused (the default); ``'default'``, the default (per-joint
        lists: the default for every joint); ``'empty'``, an empty list,
        whose meaning the description gives.  (ROS 2 cannot type an empty
        YAML sequence: it arrives unset, never as an empty list.)

    """

    name: str
    default: object
    description: str
    kind: type = None
    array: bool = False
    low: float = None
    high: float = None
    read_only: bool = True
    default_text: str = None
    if_empty: str = None

    def __post_init__(self):
        """Infer the type from a literal default; check the row."""
        if self.if_empty not in (None, 'default', 'empty'):
            raise ConfigurationError('%s: if_empty must be None, default or '
                                     'empty' % self.name)
        if self.kind is None:
            if callable(self.default):
                raise ConfigurationError(
                    '%s: a computed default needs an explicit kind'
                    % self.name)
            value = self.default
            array = isinstance(value, (list, tuple))
            if array:
                if not value:
                    raise ConfigurationError(
                        '%s: an empty list default needs an explicit kind'
                        % self.name)
                value = value[0]
            object.__setattr__(self, 'kind', type(value))
            object.__setattr__(self, 'array', array)
        if self.kind not in _SCALARS:
            raise ConfigurationError('%s: unsupported type %r'
                                     % (self.name, self.kind))
        if self.numeric and (self.low is None or self.high is None):
            raise ConfigurationError('%s: a numeric parameter needs a range'
                                     % self.name)

    @property
    def numeric(self):
        """Return whether values are int or float (not bool)."""
        return self.kind in (int, float)

    def default_for(self, values):
        """Return the default, given the values declared before this one."""
        value = self.default(values) if callable(self.default) \
            else self.default
        return self.coerce(value)

    def coerce(self, value):
        """
        Return ``value`` in this parameter's exact type, or raise.

        Ints are accepted for float parameters (``1`` for ``1.0``), tuples
        and numpy arrays for lists; bools are never numbers.
        """
        def one(v):
            if self.kind is float and isinstance(v, int) \
                    and not isinstance(v, bool):
                return float(v)
            if hasattr(v, 'item') and not isinstance(v, (str, bytes)):
                v = v.item()            # numpy scalars
                if self.kind is float and isinstance(v, int) \
                        and not isinstance(v, bool):
                    v = float(v)
            if type(v) is not self.kind:
                raise TypeError('%s must be %s%s, got %r'
                                % (self.name, self.type_name,
                                   '' if self.array else '', value))
            return v
        if self.array:
            if isinstance(value, (str, bytes)) or not hasattr(
                    value, '__iter__'):
                raise TypeError('%s must be a list of %s, got %r'
                                % (self.name, self.kind.__name__, value))
            return [one(v) for v in value]
        return one(value)

    @property
    def type_name(self):
        """Return the ROS type name: ``double``, ``string[]``, ..."""
        base = {bool: 'bool', int: 'integer', float: 'double',
                str: 'string'}[self.kind]
        return base + ('[]' if self.array else '')

    def in_range(self, value):
        """Return whether every number in ``value`` lies in the range."""
        if not self.numeric:
            return True
        vals = value if self.array else [value]
        return all(self.low <= v <= self.high for v in vals
                   if not (isinstance(v, float) and math.isnan(v))) and \
            not any(isinstance(v, float) and math.isnan(v) for v in vals)

    def descriptor(self):
        """Return the rcl_interfaces ParameterDescriptor of this row."""
        from rcl_interfaces.msg import (FloatingPointRange, IntegerRange,
                                        ParameterDescriptor, ParameterType)
        types = {
            (bool, False): ParameterType.PARAMETER_BOOL,
            (int, False): ParameterType.PARAMETER_INTEGER,
            (float, False): ParameterType.PARAMETER_DOUBLE,
            (str, False): ParameterType.PARAMETER_STRING,
            (bool, True): ParameterType.PARAMETER_BOOL_ARRAY,
            (int, True): ParameterType.PARAMETER_INTEGER_ARRAY,
            (float, True): ParameterType.PARAMETER_DOUBLE_ARRAY,
            (str, True): ParameterType.PARAMETER_STRING_ARRAY,
        }
        desc = ParameterDescriptor(
            name=self.name, type=types[(self.kind, self.array)],
            description=self.description, read_only=self.read_only)
        if self.numeric:
            rng = ' Range [%g, %g]%s.' % (self.low, self.high,
                                          ' per element' if self.array
                                          else '')
            desc.additional_constraints = rng.strip()
            if not self.array:
                # rclpy enforces ranges on scalars only; list elements are
                # checked by ParameterTable.check.
                if self.kind is float:
                    desc.floating_point_range = [FloatingPointRange(
                        from_value=float(self.low),
                        to_value=float(self.high), step=0.0)]
                else:
                    desc.integer_range = [IntegerRange(
                        from_value=int(max(self.low, -_INT_MAX - 1)),
                        to_value=int(min(self.high, _INT_MAX)), step=0)]
        return desc


class ParameterTable:
    """
    The parameters of one node, in declaration order.

    Parameters
    ----------
    *rows : Param or sequence of Param
        Rows and groups of rows; a later row may not repeat a name.

    """

    def __init__(self, *rows):
        self.rows = {}
        for item in rows:
            for p in ([item] if isinstance(item, Param) else item):
                if p.name in self.rows:
                    raise ConfigurationError('parameter %s listed twice'
                                             % p.name)
                self.rows[p.name] = p

    def __iter__(self):
        """Iterate over the rows."""
        return iter(self.rows.values())

    def __getitem__(self, name):
        """Return the row called ``name``."""
        return self.rows[name]

    @property
    def names(self):
        """Return the parameter names, in declaration order."""
        return list(self.rows)

    def defaults(self):
        """Return every default, computed ones included."""
        values = {}
        for p in self:
            values[p.name] = p.default_for(values)
        return values

    def check(self, values):
        """
        Check parameter values against the table; return them coerced.

        Raises
        ------
        ConfigurationError
            An unknown name, or a number out of range.
        TypeError
            A value of the wrong type.

        """
        out = {}
        for name, value in values.items():
            if name not in self.rows:
                raise ConfigurationError(
                    'unknown parameter %r (this node has: %s)'
                    % (name, ', '.join(self.names)))
            p = self.rows[name]
            v = p.coerce(value)
            if not p.in_range(v):
                raise ConfigurationError(
                    '%s must lie in [%g, %g], got %r'
                    % (name, p.low, p.high, value))
            out[name] = v
        return out

    def declare(self, node):
        """
        Declare every parameter on ``node``; return ``{name: value}``.

        Overrides (``--params-file``, ``-p``, ``parameter_overrides``) are
        type-checked by rclpy and range-checked here.  A list that a params
        file gives as ``[]`` arrives unset (rclpy 7.1: the YAML parser
        cannot type an empty sequence): it is what the row's ``if_empty``
        says, or refused (:meth:`_unset`).

        Raises
        ------
        ConfigurationError
            A value out of range or of the wrong type, with the name.

        """
        from rclpy.exceptions import (InvalidParameterTypeException,
                                      InvalidParameterValueException)
        values = {}
        for p in self:
            default = p.default_for(values)
            try:
                if p.array and not default:
                    raise ConfigurationError('%s: empty default' % p.name)
                param = node.declare_parameter(p.name, default,
                                               p.descriptor())
                value = param.value
            except (InvalidParameterTypeException,
                    InvalidParameterValueException) as exc:
                raise ConfigurationError(str(exc)) from None
            if value is None:
                value = self._unset(node, p, default)
            if p.array:
                value = list(value)
            if not p.in_range(value):
                raise ConfigurationError('%s must lie in [%g, %g], got %r'
                                         % (p.name, p.low, p.high, value))
            values[p.name] = value
        return values

    @staticmethod
    def _unset(node, p, default):
        """
        Return the value of a parameter an override left unset, or raise.

        Where its row takes ``[]`` (``if_empty``), a changeable parameter
        is also set to that value, typed, so that ``ros2 param get`` and
        the node's own reads see it, not an unset parameter.
        """
        if not p.array or p.if_empty is None:
            raise ConfigurationError(
                '%s is given no value: an empty list (or a null) in a params '
                'file arrives unset in ROS 2; give its value, or leave it out '
                'for its default %s' % (p.name, p.default_text or default))
        from rclpy.parameter import Parameter
        value = [] if p.if_empty == 'empty' else default
        if not p.read_only:
            res = node.set_parameters([Parameter(
                p.name, Parameter.Type(p.descriptor().type), value)])[0]
            if not res.successful:
                raise ConfigurationError('%s: %s' % (p.name, res.reason))
        return value

    def yaml(self, values, node='/**'):
        """
        ``--params-file`` text for ``values`` (default: all defaults).

        Written under the ``/**`` wildcard by default, so a renamed or
        namespaced node still reads it.
        """
        values = self.check(values)
        lines = ['%s:' % node, '  ros__parameters:']
        for name in self.names:
            if name in values:
                lines.append('    %s: %s' % (name, _yaml_value(values[name])))
        return '\n'.join(lines) + '\n'

    def markdown(self):
        """Return the docs table of the parameters."""
        head = ['| name | type | default | range | read-only | description |',
                '|---|---|---|---|---|---|']
        rows = []
        for p in self:
            default = p.default_text or _yaml_value(p.default_for(
                self.defaults()))
            rng = '[%g, %g]' % (p.low, p.high) if p.numeric else ''
            rows.append('| `%s` | %s | `%s` | %s | %s | %s |' % (
                p.name, p.type_name, default, rng,
                'yes' if p.read_only else 'no',
                p.description.replace('|', '\\|')))
        return '\n'.join(head + rows) + '\n'


def _yaml_value(v):
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isinf(v):
            return '.inf' if v > 0 else '-.inf'
        return repr(v)
    if isinstance(v, str):
        return "'%s'" % v.replace("'", "''")
    if isinstance(v, (list, tuple)):
        return '[' + ', '.join(_yaml_value(x) for x in v) + ']'
    raise TypeError('cannot write %r as a parameter' % (v,))


def per_joint_list(name, fill, description, low, high, read_only=True):
    """Return a per-joint float list row, defaulting to ``fill`` each."""
    return Param(name, lambda v: [float(fill)] * len(v['joints']),
                 description, kind=float, array=True, low=low, high=high,
                 read_only=read_only,
                 default_text='[%g] per joint' % fill, if_empty='default')


def _field_param(prefix, f, default):
    meta = dict(f.metadata)
    doc = meta.pop('doc', f.name)
    if isinstance(default, tuple):
        default = list(default)
    kind = type(default[0]) if isinstance(default, list) else type(default)
    if kind is int and not isinstance(default, bool) and f.type is float:
        kind = float
    numeric = kind in (int, float)
    low = meta.get('low', -math.inf if kind is float else -_INT_MAX - 1)
    high = meta.get('high', math.inf if kind is float else _INT_MAX)
    return Param(prefix + f.name, default, doc, kind=kind,
                 array=isinstance(default, list),
                 low=low if numeric else None,
                 high=high if numeric else None)


class dataclass_group:                     # noqa: N801 -- reads as a call
    """
    The parameters of a core dataclass's fields, under a prefix.

    ``dataclass_group('options.', PlantOptions)`` gives one row per field
    (description and limits from the field's ``metadata``), and converts
    between an instance and parameter values.
    """

    def __init__(self, prefix, cls):
        self.prefix = prefix
        self.cls = cls
        default = cls()
        self.fields = [f for f in dc_fields(cls) if f.init]
        self.params = [_field_param(prefix, f, getattr(default, f.name))
                       for f in self.fields]

    def __iter__(self):
        """Iterate over the rows."""
        return iter(self.params)

    def values_of(self, obj):
        """Return parameter values for an instance."""
        out = {}
        for f in self.fields:
            v = getattr(obj, f.name)
            out[self.prefix + f.name] = list(v) if isinstance(
                v, tuple) else v
        return out

    def build(self, values):
        """Build the instance from parameter values (or raise)."""
        kwargs = {}
        for f in self.fields:
            v = values[self.prefix + f.name]
            kwargs[f.name] = tuple(v) if isinstance(v, list) else v
        return self.cls(**kwargs)


class plant_model_group:                   # noqa: N801 -- reads as a call
    """
    ``model.type`` and the fields of every registered plant model.

    The fields of all models in :data:`.core.plant.PLANT_MODELS` share the
    ``model.`` prefix (their names differ); ``model.type`` selects which
    model the values build.  A new model registered there needs no change
    in any node.
    """

    def __init__(self, prefix='model.', purpose='the simulated plant'):
        from ff_snap_ros.core import plant as pl
        self.prefix = prefix
        self.kinds = {kind: dataclass_group(prefix, cls)
                      for kind, cls in pl.PLANT_MODELS.items()}
        self.params = [Param(prefix + 'type', 'modal',
                             'Model of %s: one of %s.'
                             % (purpose, ', '.join(sorted(self.kinds))))]
        seen = set()
        for group in self.kinds.values():
            for p in group:
                if p.name not in seen:
                    seen.add(p.name)
                    self.params.append(p)

    def __iter__(self):
        """Iterate over the rows."""
        return iter(self.params)

    def values_of(self, model):
        """Return parameter values for a model (its type and fields)."""
        return {self.prefix + 'type': model.kind,
                **self.kinds[model.kind].values_of(model)}

    def build(self, values):
        """Build the selected model from parameter values (or raise)."""
        kind = values[self.prefix + 'type']
        if kind not in self.kinds:
            raise ConfigurationError('%stype must be one of %s, got %r'
                                     % (self.prefix, sorted(self.kinds),
                                        kind))
        return self.kinds[kind].build(values)
