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
The comparison's methods: one table that every caller reads.

A method is what the loop feeds forward: nothing (feedback only), the
basis functions of one registered differentiator
(:data:`.differentiators.DIFFERENTIATORS`), optionally evaluated on a
reference shifted in time, or a model inversion (:data:`.ptc.INVERSIONS`)
that makes the whole u_ff from the nominal plant model, with no theta.
The offline loop (:func:`.loop.run_method`), the ROS bringup
(``ff_snap_ros.bringup.node_configs``), the demo's table and the tuner all
look methods up here; to add one, add a row to :data:`METHODS`.
"""

from dataclasses import dataclass

from .differentiators import differentiator as _lookup
from .errors import ConfigurationError
from .ptc import INVERSIONS

__all__ = ['Method', 'METHODS', 'NAMES', 'method']


@dataclass(frozen=True)
class Method:
    """
    One row of the comparison.

    Attributes
    ----------
    name : str
        Key (``--methods``, the logger's run name).
    label : str
        Row label of the demo's table.
    differentiator : str or None
        Registered differentiator of the feedforward; None: feedback only.
    shift : float
        Time shift of the reference the feedforward sees [samples]: the
        half-sample baseline evaluates it at ``(k + 1/2) Ts``.
    inversion : str or None
        Registered model inversion (:data:`.ptc.INVERSIONS`) that makes
        the whole u_ff from the nominal model, with no basis and no theta;
        exclusive with ``differentiator``.

    """

    name: str
    label: str
    differentiator: str = None
    shift: float = 0.0
    inversion: str = None

    def __post_init__(self):
        """Check that the differentiator or inversion is registered."""
        if self.differentiator is not None:
            _lookup(self.differentiator)
        if self.inversion is not None:
            if self.differentiator is not None:
                raise ConfigurationError(
                    'a method has a differentiator or an inversion, not both')
            if self.inversion not in INVERSIONS:
                raise ConfigurationError(
                    'inversion must be one of %s, got %r'
                    % (sorted(INVERSIONS), self.inversion))

    @property
    def feedforward(self):
        """Return whether the method feeds anything forward."""
        return self.differentiator is not None or self.inversion is not None

    @property
    def learnable(self):
        """Return whether the method has a theta (a basis) to learn."""
        return self.differentiator is not None


#: The methods of the demo, in the order of its table.
METHODS = {m.name: m for m in (
    Method('feedback', 'feedback only'),
    Method('sampled', 'sampled r(k Ts) derivatives', 'sampled'),
    Method('sampled_half', 'sampled half a sample later', 'sampled', 0.5),
    Method('bd', 'backward differentiator (bd)', 'bd'),
    Method('mr', 'multirate ZOH (mr)', 'mr'),
    Method('ptc', 'perfect tracking control (PTC)', inversion='ptc'),
)}

#: Method names, in table order.
NAMES = tuple(METHODS)


def method(name):
    """Return the :class:`Method` called ``name`` (or raise, listing all)."""
    if isinstance(name, Method):
        return name
    try:
        return METHODS[name]
    except (KeyError, TypeError):
        raise ConfigurationError('method must be one of %s, got %r'
                                 % (list(NAMES), name)) from None
