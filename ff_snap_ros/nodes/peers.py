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
Peers that do not fit: another mode, ts, joints or actuation delay.

A loop node's messages say what their writer runs with: the epoch in
``header.frame_id`` is followed by the writer's ``ts`` and, from the
plant, its ``mode`` and ``actuation_delay``
(:func:`ff_snap_ros.wire.layouts.loop_frame`); the joint names are in
every message, in the writer's order.  :class:`PeerCheck` compares that
with the reading node's own parameters, once per writer's stream (the
verdict is kept): a writer that does not fit is reported once, as an
ERROR that names the parameter to change and both values, counted on
``/diagnostics`` (``mismatch.<kind>``) and, but for an actuation delay
(the loop still runs, uncompensated), refused: a loop of nodes that
count samples differently runs no meaningful experiment, and says so
instead of running it in silence.
"""

import collections
from dataclasses import dataclass

__all__ = ['KINDS', 'Mismatch', 'PeerCheck', 'mismatches']

#: What a peer can differ in (``mismatch.<kind>`` on /diagnostics).
KINDS = ('mode', 'ts', 'joints', 'actuation_delay')


@dataclass(frozen=True)
class Mismatch:
    """
    One way a writer does not fit the reading node.

    ``text`` says what differs and which parameter to set ("set x:=1
    here, or x:=2 there"); ``refuse``: its messages are not taken.
    """

    kind: str
    text: str
    refuse: bool = True


def _sec(ns):
    return '%g' % (ns * 1e-9)


def _joints(names):
    return '[%s]' % ', '.join(names)


def mismatches(ts_ns, joints, timing, names):
    """
    Return the :class:`Mismatch` es of a writer with every loop node.

    ``timing`` and ``names`` are what its message says
    (:func:`ff_snap_ros.wire.layouts.writer_says`).  A writer that says
    nothing of its timing (a robot, your own code) is only checked as
    before, by the layout (names as a set); a loop node must have the same
    ``ts`` and the same ``joints`` in the same order, since the effort
    command carries no names.
    """
    out = []
    if timing is None:
        return out
    theirs = timing.get('ts')
    if theirs is not None and theirs != ts_ns:
        out.append(Mismatch('ts', 'has ts %s s, this node %s s: set '
                            'ts:=%s here, or ts:=%s there'
                            % (_sec(theirs), _sec(ts_ns), _sec(theirs),
                               _sec(ts_ns))))
    if names is not None and list(names) != list(joints):
        order = sorted(names) == sorted(joints)
        out.append(Mismatch(
            'joints', 'has joints %s, this node %s%s: set joints:=%s here, '
            'or joints:=%s there (the effort command carries no names)'
            % (_joints(names), _joints(joints),
               ' (another order)' if order else '', _joints(names),
               _joints(joints))))
    return out


class PeerCheck:
    """
    The verdicts on a node's writers, their reports and counts.

    ``rules(what, timing)`` returns the node's own :class:`Mismatch` es
    for a writer's timing (the plant's mode, its actuation delay), beyond
    the ts and joints every node checks.
    """

    #: Verdicts kept (one per writer's stream and epoch); then forgotten.
    KEEP = 256

    def __init__(self, node, rules=None):
        self.node = node
        self.rules = rules
        self.counts = collections.Counter()     # kind -> messages
        self.reports = []                       # the ERRORs logged
        self.new = set()                        # kinds since last report
        self._verdicts = {}
        self._told = set()
        self._unnamed = {}           # told key -> messages before a name

    def verdict(self, what, topic, msg):
        """
        Return the mismatches of the writer of ``msg`` (empty: it fits).

        Counted per message under ``mismatch.<kind>``; each is logged
        once per input and value.
        """
        from ff_snap_ros.wire import layouts as itf
        timing, names = itf.writer_says(msg)
        key = (what, None if timing is None else tuple(timing.items()),
               None if names is None else tuple(names))
        found = self._verdicts.get(key)
        if found is None:
            found = tuple(self._judge(what, timing, names))
            if len(self._verdicts) >= self.KEEP:
                self._verdicts.clear()
            self._verdicts[key] = found
        for m in found:
            self.counts[m.kind] += 1
            self.new.add(m.kind)
            told = (what, m.kind, m.text)
            if told not in self._told:
                # Said once, naming the writer: a message can come before
                # the graph knows its node; then wait for a few more.
                writers = _writers(self.node, topic)
                self._unnamed[told] = self._unnamed.get(told, 0) + 1
                if writers or self._unnamed[told] > UNNAMED_WAIT:
                    self._told.add(told)
                    self._report(topic, m, writers or 'its writer')
        return found

    def accept(self, what, topic, msg):
        """Return whether ``msg`` is taken (no mismatch that refuses it)."""
        return not any(m.refuse for m in self.verdict(what, topic, msg))

    def _judge(self, what, timing, names):
        node = self.node
        out = mismatches(node.ts_ns, node.joints, timing, names)
        if timing is not None and self.rules is not None:
            out += self.rules(what, timing)
        return out

    def _report(self, topic, m, writers):
        node = self.node
        text = 'mismatch (%s): %s from %s %s. %s (mismatch.%s on ' \
            '/diagnostics)' % (
                m.kind, topic, writers, m.text,
                'Its messages are refused while they differ' if m.refuse
                else 'The loop runs on', m.kind)
        self.reports.append(text)
        node.get_logger().error(text)

    def values(self):
        """Return ``{'mismatch.<kind>': count}`` for /diagnostics."""
        return {'mismatch.%s' % k: self.counts[k] for k in KINDS
                if k in self.counts}

    def since_last(self):
        """Return (and forget) the kinds found since the last call."""
        kinds, self.new = sorted(self.new), set()
        return kinds


#: The name rmw gives a writer whose node the graph does not know yet.
UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'

#: Mismatching messages to wait for the writer's name before saying it.
UNNAMED_WAIT = 50


def _writers(node, topic):
    """Return the nodes that write ``topic``, as the graph has them."""
    try:
        infos = node.get_publishers_info_by_topic(topic)
    except Exception:            # the graph is a courtesy here, never fatal
        infos = []
    names = sorted({('%s/%s' % (i.node_namespace.rstrip('/'), i.node_name))
                    for i in infos if i.node_name != UNKNOWN_NODE})
    return ', '.join(names)
