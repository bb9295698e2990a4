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
Plausibility of stamps: one far-off stamp must not derail a stream.

A node that follows a stream of stamped samples (k = stamp / Ts) keeps the
index it is at.  A message whose index lies within ``[last - behind, last
+ ahead]`` is plausible.  One outside is refused -- a single message
stamped 10^6 samples ahead (or at 2^31 s) would otherwise move the node's
notion of "now" there and freeze it, or make it allocate the samples in
between -- unless ``confirm`` consecutive messages agree on the new place
(each later than the previous, by at most ``ahead``): then the stream has
really moved (a node restarted, a new run's indices), and the gate follows
it.  A message repeated (a stuck or replaying publisher) never confirms
itself.

Stamps off the grid.  A command stamped with its sender's own ``now()``
(ros2_control's topic-based hardware interface) takes effect when it
arrives, so its stamp is not an index; :class:`ArrivalStampCheck` only
asks it to be plausible against the arrival instant.
"""

from .checks import integer

__all__ = ['ArrivalStampCheck', 'StampGate']


class StampGate:
    """
    The plausible-index window of one input stream.

    Parameters
    ----------
    ahead, behind : int
        Samples a message may lie ahead of, or behind, the stream's last
        index, >= 1.
    confirm : int
        Consecutive messages that must agree before a jump outside the
        window is followed, >= 2.

    """

    def __init__(self, ahead=100, behind=100, confirm=3):
        self.ahead = integer('ahead', ahead)
        self.behind = integer('behind', behind)
        self.confirm = integer('confirm', confirm, minimum=2)
        self.reset()

    def reset(self):
        """Forget the stream: the next index is taken as it comes."""
        self.last = None
        self._candidates = []
        self.refused = 0
        self.jumps = 0

    def check(self, k):
        """
        Return None if index ``k`` is plausible (and note it), else why not.

        A jump confirmed by ``confirm`` consecutive messages is accepted
        (and counted in ``jumps``).
        """
        k = int(k)
        if self.last is None or \
                self.last - self.behind <= k <= self.last + self.ahead:
            self.last = k if self.last is None else max(self.last, k)
            self._candidates = []
            return None
        c = self._candidates
        if c and 0 < k - c[-1] <= self.ahead:
            c.append(k)
        else:
            self._candidates = c = [k]
        if len(c) >= self.confirm:
            self.last = k
            self._candidates = []
            self.jumps += 1
            return None
        self.refused += 1
        return ('sample %d is %+d samples from the stream (at %d; window '
                '-%d/+%d)' % (k, k - self.last, self.last, self.behind,
                              self.ahead))


class ArrivalStampCheck:
    """
    Plausibility of a stamp that is not on the sample grid.

    The message acts from its arrival; its stamp (the sender's ``now()``)
    is checked, not used.  A zero stamp means "now" (a hand-published
    message) and passes.  Otherwise the stamp must lie within
    ``window_ns`` of the arrival instant -- further away, the sender's
    clock is not ours (sim time against wall time) or the message is stale
    -- and must not be older than the last stamp accepted: an older
    command arriving late (another publisher, a reordering) must not
    replace a newer one.

    Parameters
    ----------
    window_ns : int
        Largest ``|stamp - arrival|`` [ns], >= 1.

    """

    def __init__(self, window_ns):
        self.window_ns = integer('window_ns', window_ns)
        self.reset()

    def reset(self):
        """Forget the last stamp accepted."""
        self.last = None
        self.refused = 0

    def check(self, stamp_ns, arrival_ns):
        """Return None if ``stamp_ns`` is plausible (and note it), else why."""
        stamp_ns, arrival_ns = int(stamp_ns), int(arrival_ns)
        if stamp_ns == 0:
            return None
        off = stamp_ns - arrival_ns
        if abs(off) > self.window_ns:
            self.refused += 1
            return ('stamp %.6f s is %+.3f s from its arrival (window '
                    '%.3f s): not the same clock, or stale'
                    % (stamp_ns * 1e-9, off * 1e-9, self.window_ns * 1e-9))
        if self.last is not None and stamp_ns < self.last:
            self.refused += 1
            return ('stamp %.6f s is %.6f s older than the last accepted '
                    'command: out of order' % (stamp_ns * 1e-9,
                                               (self.last - stamp_ns) * 1e-9))
        self.last = stamp_ns
        return None
