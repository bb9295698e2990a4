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
Argument checks shared by the core modules.

Each raises :class:`.errors.ConfigurationError` (a ``ValueError``) whose
message starts with the argument's name, so a caller (or a node's log)
says which input is wrong and why; a value of the wrong type raises
``TypeError``.
"""

import math

from .errors import ConfigurationError

__all__ = ['integer', 'number', 'per_joint']


def number(name, value, positive=False, nonnegative=False):
    """
    Return ``value`` as a finite float, or raise naming ``name``.

    Parameters
    ----------
    name : str
        Argument name for the message.
    value : object
        The value to check.
    positive, nonnegative : bool
        Also require > 0, or >= 0.

    """
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise TypeError('%s must be a number, got %r'
                        % (name, value)) from None
    if not math.isfinite(value):
        raise ConfigurationError('%s must be finite, got %r' % (name, value))
    if positive and value <= 0:
        raise ConfigurationError(
            '%s must be finite and > 0, got %r' %
            (name, value))
    if nonnegative and value < 0:
        raise ConfigurationError(
            '%s must be finite and >= 0, got %r'
            % (name, value))
    return value


def integer(name, value, minimum=1):
    """Return ``value`` as an int >= ``minimum``, or raise naming ``name``."""
    if isinstance(value, bool):
        raise ConfigurationError(
            '%s must be an integer >= %d, got %r'
            % (name, minimum, value))
    try:
        ok = int(value) == value and value >= minimum
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ConfigurationError(
            '%s must be an integer >= %d, got %r'
            % (name, minimum, value))
    return int(value)


def per_joint(name, values, joints, default):
    """
    Expand a per-joint list: empty means ``default`` for every joint.

    Returns a list of ``joints`` finite floats, or raises naming ``name``.
    """
    values = [] if values is None else list(values)
    if not values:
        return [float(default)] * joints
    if len(values) != joints:
        raise ConfigurationError(
            '%s must have one entry per joint (%d), got %d' %
            (name, joints, len(values)))
    return [number(name, v) for v in values]
