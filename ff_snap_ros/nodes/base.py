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
The base of the loop's nodes: what every node of the loop shares.

:class:`LoopNode` owns the contract the five nodes have in common:

* parameters declared from the node's one table (``PARAMETERS``, see
  :mod:`.parameters`), the shared timing (``joints``, ``ts`` and, for
  fine-grid nodes, ``substeps``) checked once;
* per-reason counters of rejected input (:meth:`LoopNode.reject`: counted,
  logged throttled, never raised);
* the ``~/reset`` service (calls :meth:`LoopNode.on_reset`) and the
  ``~/matched`` service (matched peers per endpoint, JSON);
* the topics it reads and writes (:meth:`LoopNode.endpoints`), from which
  bringup derives the expected graph;
* ``main()``: the Jazzy idiom (:func:`.common.run`).
"""

import collections
import json

from rclpy.node import Node
from std_srvs.srv import Trigger

from ff_snap_ros import interfaces as itf
from ff_snap_ros.core import paper
from ff_snap_ros.core.errors import ConfigurationError
from ff_snap_ros.nodes.common import matched_endpoints, run
from ff_snap_ros.nodes.parameters import Param

__all__ = ['FINE', 'LoopNode', 'TIMING']

#: Parameters every node of the loop has.
TIMING = (
    Param('joints', ['joint1'], 'Joint names, in order.'),
    Param('ts', paper.TS, 'Control period [s].', low=1e-6, high=10.0),
)

#: The fine grid, for the nodes that publish or record it.
FINE = (
    Param('substeps', paper.SUBSTEPS, 'Fine-grid points per period.',
          low=1, high=10000),
)


class LoopNode(Node):
    """
    A node of the loop; subclasses set ``NAME`` and ``PARAMETERS``.

    After ``__init__`` the node has ``params`` (every parameter's value),
    ``joints`` (names), ``ts`` [s], ``ts_ns`` and, with a fine grid,
    ``substeps`` and ``h_ns``; ``counters`` counts rejections per reason.
    """

    NAME = None
    PARAMETERS = None

    def __init__(self, **kwargs):
        super().__init__(self.NAME, **kwargs)
        self.params = self.PARAMETERS.declare(self)
        self.joints = list(self.params['joints'])
        self.ts = self.params['ts']
        if not self.joints or len(set(self.joints)) != len(self.joints):
            raise ConfigurationError(
                'joints must be unique, non-empty names, got %s'
                % self.joints)
        try:
            self.ts_ns = itf.period_ns(self.ts)
            if 'substeps' in self.params:
                self.substeps = self.params['substeps']
                self.h_ns = itf.period_ns(self.ts / self.substeps,
                                          'ts/substeps')
                if self.h_ns * self.substeps != self.ts_ns:
                    raise ValueError('ts must be a whole number of substeps '
                                     'ns')
        except ValueError as exc:
            raise ConfigurationError(str(exc)) from None
        self.counters = collections.Counter()
        self.create_service(Trigger, '~/reset', self._on_reset_service)
        self.create_service(Trigger, '~/matched', self._on_matched_service)

    # -- the shared contract ---------------------------------------------------

    @classmethod
    def endpoints(cls, params):
        """
        Return the relative topics the node writes and reads.

        ``params`` are its parameter values (defaults filled in).
        Returns ``(publishes, subscribes)``, two tuples of topic names.
        """
        raise NotImplementedError

    @property
    def rejected(self):
        """Return the number of rejected inputs, all reasons together."""
        return sum(self.counters.values())

    def reject(self, what, reason):
        """
        Refuse one bad input: count it under ``what`` and say why.

        The warning is throttled to once a second, so a stream of bad
        messages cannot flood the log; the node keeps its last valid data.
        """
        self.counters[what] += 1
        self.get_logger().warn('%s rejected: %s' % (what, reason),
                               throttle_duration_sec=1.0)

    def on_reset(self):
        """Return to the initial state; return a message for the reply."""
        return 'reset'

    def _on_reset_service(self, request, response):
        response.message = self.on_reset()
        response.success = True
        return response

    def _on_matched_service(self, request, response):
        response.success = True
        response.message = json.dumps(matched_endpoints(self))
        return response

    @classmethod
    def main(cls, args=None):
        """Run the node with the Jazzy idiom; return the exit code."""
        return run(cls, args)
