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
Trials on a live loop, through what a machine's loop offers.

:class:`LiveLoop` is the tuner's node.  It reads ``joint_states`` (y[k]),
``reference`` (r[k], r'[k]), logger_node's ``tracking_error`` (e(t), when
a logger with a fine-grid plant output runs), trajectory_node's
``goal_events`` and every node's ``/diagnostics``; it writes ``goal`` and
sets feedforward_node's ``theta`` parameter.  Nothing of a simulator is
used: a robot running the loop's nodes offers all of it.

:class:`Trials` runs one trial (:meth:`Trials.run`): to the start with a
goal if the loop is elsewhere, theta set while at rest (feedforward_node
applies it at its next frame boundary, and at rest u_ff is zero whatever
theta is), wait until settled, the move as a goal, the window aligned on
the switch sample trajectory_node reports, the counters of
``/diagnostics`` before and after.  A trial whose error exceeds the abort
bound, or during which a node reports a limit hit, is aborted: the last
good theta goes back and the loop is sent to the start.  The maths is in
:mod:`ff_snap_ros.core.trials`.
"""

from dataclasses import dataclass, field
import time
import uuid

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import numpy as np
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from ff_snap_ros.core import trials as tr
from ff_snap_ros.nodes.common import (EVENTS_QOS, GOAL_QOS, INPUT_QOS,
                                      spin_until)
from ff_snap_ros.wire import layouts as itf

__all__ = ['LiveLoop', 'Safety', 'Stream', 'TrialResult', 'Trials']

#: Samples of each stream kept (older ones are dropped): 20 s at 5 ms.
KEEP = 4000


class Stream(dict):
    """
    Rows of one stream by sample index: the last :data:`KEEP` kept.

    Adding a row costs O(1), and so does :attr:`newest`, whatever the
    length: the callbacks and the spin conditions run for every message
    (an O(KEEP) sweep per message, as here before, took 1.25 ms a message
    on the loaded machine once the streams were full: a core at 200 Hz).
    """

    def __init__(self, keep=KEEP):
        super().__init__()
        self.keep, self.newest = int(keep), None

    def put(self, k, row):
        """Add the row of sample ``k``; drop the row ``keep`` samples older."""
        self[k] = row
        self.pop(k - self.keep, None)
        if self.newest is None or k > self.newest:
            self.newest = k
        if len(self) > 2 * self.keep:     # rows of samples that never came
            for old in [i for i in self if i <= self.newest - self.keep]:
                del self[old]


class LiveLoop(Node):
    """The tuner's node: the loop's topics and feedforward_node's theta."""

    def __init__(self, context, joints, ts, substeps, fine_layout='compact',
                 feedforward='feedforward_node', feedback='feedback_node'):
        super().__init__('ff_snap_ros_tuner', context=context)
        self.joints, self.ts, self.substeps = list(joints), ts, substeps
        self.ts_ns = itf.period_ns(ts)
        self.h_ns = self.ts_ns // substeps
        self.y, self.r, self.rv, self.fine = (Stream() for _ in range(4))
        self.events, self.diag, self.diag_time = {}, {}, {}
        self.bad = 0
        self.create_subscription(JointState, 'joint_states', self._on_y,
                                 INPUT_QOS)
        self.create_subscription(JointTrajectory, 'reference', self._on_r,
                                 INPUT_QOS)
        self.create_subscription(itf.FINE_TYPES[fine_layout],
                                 'tracking_error', self._on_fine, INPUT_QOS)
        self.create_subscription(DiagnosticStatus, 'goal_events',
                                 self._on_event, EVENTS_QOS)
        self.create_subscription(DiagnosticArray, '/diagnostics',
                                 self._on_diag, 50)
        self.goal_pub = self.create_publisher(JointTrajectory, 'goal',
                                              GOAL_QOS)
        self.params = AsyncParameterClient(self, feedforward)
        self.feedback_params = AsyncParameterClient(self, feedback)

    def _on_y(self, msg):
        try:
            k, vals = itf.unpack_joint_values(msg, self.joints, self.ts_ns)
        except itf.InterfaceError:
            self.bad += 1
            return
        self.y.put(k, vals)

    def _on_r(self, msg):
        try:
            k0, states = itf.unpack_reference(msg, self.joints, self.ts_ns)
        except itf.InterfaceError:
            self.bad += 1
            return
        for p in range(states.shape[0]):
            self.r.put(k0 + p, states[p, :, 0])
            self.rv.put(k0 + p, states[p, :, 1])

    def _on_fine(self, msg):
        try:
            k0, v = itf.unpack_fine(msg, self.joints, self.ts_ns, self.h_ns)
        except itf.InterfaceError:
            self.bad += 1
            return
        n = self.substeps
        for p in range(v.shape[0] // n):
            self.fine.put(k0 + p, v[p * n:(p + 1) * n])

    def _on_event(self, msg):
        values = {kv.key: kv.value for kv in msg.values}
        self.events.setdefault(msg.name, []).append((msg.message, values))

    def _on_diag(self, msg):
        now = time.monotonic()
        for st in msg.status:
            self.diag[st.hardware_id] = {kv.key: kv.value for kv in st.values}
            self.diag_time[st.hardware_id] = now

    def fine_available(self):
        """Return True when a logger sends e(t) and a plant its y(t)."""
        return self.count_publishers('tracking_error') > 0 and \
            self.count_publishers('output_fine') > 0

    def publish_goal(self, targets):
        """Publish a goal visiting ``targets`` (P, J) in turn; its id."""
        gid = uuid.uuid4()
        msg = JointTrajectory()
        msg.header.frame_id = str(gid)
        msg.joint_names = list(self.joints)
        for row in np.atleast_2d(targets):
            pt = JointTrajectoryPoint()
            pt.positions = [float(x) for x in row]
            msg.points.append(pt)
        self.goal_pub.publish(msg)
        return str(gid)

    def latest(self, rows, count):
        """Return the last ``count`` consecutive rows ending at the newest."""
        if not rows:
            return None
        k = rows.newest
        out = [rows.get(i) for i in range(k - count + 1, k + 1)]
        return None if any(v is None for v in out) else np.array(out)


@dataclass
class Safety:
    """
    The bounds of trials on a machine.

    Attributes
    ----------
    abort_error : float
        |e[k]| beyond this aborts the trial [rad].
    trust_region : float
        Ratio of :func:`ff_snap_ros.core.trials.trust_region`.
    max_missed : int
        A trial with more missed samples is repeated, never learned from.
    max_repeats : int
        Repeats of one trial before the tuning gives up (aborted).
    jump_factor : float
        A trial whose RMS error exceeds this factor times what the trial
        before and the step allow jumped: it is repeated
        (:func:`ff_snap_ros.core.trials.jump_bound`).
    effort_margin : float
        Share of feedback_node's ``max_effort`` a trial's peak effort may
        reach on the nominal model; a step beyond it is shrunk, a trial
        that cannot be brought within it is refused.
    settle_error, settle_velocity : float
        Bounds of :func:`ff_snap_ros.core.trials.settled`.
    settle_samples : int
        Samples the settling test looks at.
    settle_timeout : float
        Seconds to wait for the loop to settle.

    """

    abort_error: float = 0.01
    trust_region: float = 0.5
    max_missed: int = 2
    max_repeats: int = 3
    jump_factor: float = tr.JUMP_FACTOR
    effort_margin: float = 0.8
    settle_error: float = 2e-6
    settle_velocity: float = 1e-4
    settle_samples: int = 40
    settle_timeout: float = 30.0


@dataclass
class TrialResult:
    """One trial: theta, its error, and how it went."""

    index: int
    kind: str
    theta: np.ndarray
    error: object = None                # the learning error (or None)
    error_kind: str = 'on-sample'
    rms_on_sample: float = float('nan')
    rms_fine: float = None
    missed: int = 0
    lost: int = 0                       # of missed: never reached the tuner
    aborted: bool = False
    reason: str = ''
    switch_sample: int = None
    seconds: float = 0.0
    repeat: bool = field(default=False)
    attempt: int = 0                    # 0, then 1, 2, ... for its repeats
    peak_effort: float = None           # predicted on the nominal model

    @property
    def learnable(self):
        """Return True if the trial may be learned from."""
        return not self.aborted and not self.repeat and \
            self.error is not None and bool(np.all(np.isfinite(self.error)))

    def record(self):
        """Return the trial as JSON-ready values."""
        return dict(index=self.index, kind=self.kind,
                    theta=[float(v) for v in self.theta],
                    rms_on_sample=_num(self.rms_on_sample),
                    rms_fine=_num(self.rms_fine), missed=int(self.missed),
                    lost=int(self.lost),
                    aborted=bool(self.aborted), repeated=bool(self.repeat),
                    attempt=int(self.attempt), reason=self.reason,
                    predicted_peak_effort=_num(self.peak_effort),
                    switch_sample=self.switch_sample,
                    seconds=round(float(self.seconds), 3))


def _num(v):
    return None if v is None or not np.isfinite(v) else float(v)


class Trials:
    """
    Trials of one plan on a live loop (:class:`LiveLoop`).

    Parameters
    ----------
    live : LiveLoop
    executor : rclpy executor that spins ``live``
    plan : ff_snap_ros.core.trials.TrialPlan
    safety : Safety
    fine : bool
        Learn from e(t) (logger's ``tracking_error``) instead of e[k].

    """

    def __init__(self, live, executor, plan, safety, fine=False):
        self.live, self.executor, self.plan = live, executor, plan
        self.safety, self.fine = safety, fine
        self.good = None            # the last good theta (flat)
        self.count = 0

    def spin_until(self, done, timeout):
        """Spin the executor until ``done()``; return it."""
        return spin_until(self.executor, done, timeout, step=0.01)

    # -- theta -------------------------------------------------------------

    def _wait(self, future, what, timeout=30.0):
        if not self.spin_until(future.done, timeout):
            raise TimeoutError('%s did not answer' % what)
        return future.result()

    def get_theta(self):
        """Return feedforward_node's theta (flat)."""
        client = self.live.params
        if not self.spin_until(client.services_are_ready, 30.0):
            raise TimeoutError('feedforward_node parameters not available')
        res = self._wait(client.get_parameters(['theta']), 'get_parameters')
        return np.array(res.values[0].double_array_value, dtype=float)

    def set_theta(self, theta):
        """Set feedforward_node's theta; raise if it is refused."""
        client = self.live.params
        if not self.spin_until(client.services_are_ready, 30.0):
            raise TimeoutError('feedforward_node parameters not available')
        value = [float(v) for v in np.ravel(theta)]
        res = self._wait(client.set_parameters(
            [Parameter('theta', value=value)]), 'set_parameters')
        for r in res.results:
            if not r.successful:
                raise ValueError('theta refused: %s' % r.reason)

    def max_effort(self, timeout=5.0):
        """Return feedback_node's ``max_effort`` (None: no answer)."""
        client = self.live.feedback_params
        if not self.spin_until(client.services_are_ready, timeout):
            return None
        future = client.get_parameters(['max_effort'])
        if not self.spin_until(future.done, timeout):
            return None
        values = future.result().values
        return float(parameter_value_to_python(values[0])) if values \
            else None

    # -- goals and settling -------------------------------------------------

    def event(self, gid, states, timeout=30.0):
        """Wait for the goal's event in ``states``; return (state, values)."""
        found = []

        def seen():
            for message, values in self.live.events.get(gid, ()):
                state = message.split(':')[0]
                if state in states or state == 'rejected':
                    found.append((state, values, message))
                    return True
            return False
        if not self.spin_until(seen, timeout):
            raise TimeoutError('goal %s: no %s event' % (gid, states))
        state, values, message = found[0]
        if state == 'rejected':
            raise ValueError('goal %s: %s' % (gid, message))
        return state, values

    def go_to_start(self, force=False):
        """Send the loop to the trial's start with a goal, unless there."""
        ref = self.live.latest(self.live.r, 1)
        if not force and ref is not None and \
                np.all(np.abs(ref[0] - self.plan.start) <= 1e-12):
            return
        gid = self.live.publish_goal(self.plan.start[None, :])
        self.event(gid, ('succeeded',), 60.0)

    def wait_settled(self):
        """Wait until the loop is at rest within the settling bounds."""
        s, live = self.safety, self.live
        n = int(s.settle_samples)

        def ok():
            y = live.latest(live.y, n)
            if y is None:
                return False
            k = live.y.newest
            r = [live.r.get(i) for i in range(k - n + 1, k + 1)]
            rv = [live.rv.get(i) for i in range(k - n + 1, k + 1)]
            if any(v is None for v in r + rv):
                return False
            return tr.settled(y, np.array(r), np.array(rv), live.ts,
                              s.settle_error, s.settle_velocity)
        if not self.spin_until(ok, s.settle_timeout):
            y = live.latest(live.y, n)
            r = live.latest(live.r, n)
            raise TimeoutError(
                'the loop did not settle within %.0f s (RMS e bound %.3g, '
                'velocity bound %.3g; last y %s, r %s)'
                % (s.settle_timeout, s.settle_error, s.settle_velocity,
                   None if y is None else y[-1], None if r is None
                   else r[-1]))

    def snapshot(self, timeout=3.0):
        """Return the /diagnostics values once every node has reported anew."""
        t0 = time.monotonic()
        self.spin_until(lambda: self.live.diag and all(
            t > t0 for t in self.live.diag_time.values()), timeout)
        return {k: dict(v) for k, v in self.live.diag.items()}

    # -- one trial ------------------------------------------------------------

    def run(self, theta, kind='ilc', attempt=0, peak_effort=None):
        """Run one trial with ``theta`` (flat); return its TrialResult."""
        t0 = time.monotonic()
        theta = np.asarray(theta, dtype=float).reshape(-1)
        res = TrialResult(self.count, kind, theta,
                          error_kind='fine' if self.fine else 'on-sample',
                          attempt=attempt, peak_effort=peak_effort)
        self.count += 1
        self.go_to_start()
        self.set_theta(theta)
        self.wait_settled()
        before = self.snapshot()
        gid = self.live.publish_goal(self.plan.goal.targets)
        _, values = self.event(gid, ('accepted',))
        res.switch_sample = int(values['switch_sample'])
        first = res.switch_sample - self.plan.pre
        last = first + self.plan.samples - 1
        res.reason = self._watch(first, last, before)
        if res.reason.startswith('no measurement'):
            # The tuner lost the stream, not the loop its samples: a
            # trial to repeat, never to learn from.
            res.repeat = True
            res.missed = res.lost = self.plan.samples
        elif not res.reason:
            self._measure(res, first, before)
        if res.reason and not res.repeat:
            res.aborted = True
            self.abort()
        res.seconds = time.monotonic() - t0
        return res

    def _watch(self, first, last, before):
        """Spin until y[last] arrived; return why to abort ('' if not)."""
        live, bound = self.live, self.safety.abort_error
        checked = [first]
        why = []

        def done():
            k = checked[0]
            newest = min(first - 1 if live.y.newest is None
                         else live.y.newest, last)
            while k <= newest:          # a sample that never came: skipped
                r, y = live.r.get(k), live.y.get(k)
                if r is not None and y is not None and \
                        np.abs(r - y).max() > bound:
                    why.append('|e[%d]| = %.3g > %.3g' % (
                        k, np.abs(r - y).max(), bound))
                    return True
                k += 1
            checked[0] = k
            hits = tr.counter_increase(before, live.diag,
                                       tr.DIAGNOSTIC_LIMITS)
            if hits:
                why.append('a node reports %d limit hits (%s)'
                           % (hits, ', '.join(tr.DIAGNOSTIC_LIMITS)))
                return True
            return k > last
        seconds = (last - first) * live.ts + 10.0
        if not self.spin_until(done, seconds):
            return 'no measurement of sample %d within %.0f s' % (last,
                                                                  seconds)
        return why[0] if why else ''

    def _measure(self, res, first, before):
        """Fill in the trial's errors, RMS and missed samples."""
        live, m = self.live, self.plan.samples
        jj, n = len(live.joints), live.substeps
        e, gaps = tr.sample_error(live.r, live.y, first, m, jj)
        res.rms_on_sample = tr.rms(e)
        if self.fine or live.fine_available():
            self.spin_until(lambda: all(first + i in live.fine
                                        for i in range(m)), 5.0)
            ef, fine_gaps = tr.fine_error(live.fine, first, m, n, jj)
            res.rms_fine = tr.rms(ef)
            if self.fine:
                e, gaps = ef, gaps + fine_gaps
        after = self.snapshot()
        res.lost = gaps
        res.missed = gaps + tr.counter_increase(before, after,
                                                tr.DIAGNOSTIC_MISSES)
        hits = tr.counter_increase(before, after, tr.DIAGNOSTIC_LIMITS)
        if hits:
            res.reason = 'a node reports %d limit hits' % hits
        res.error = e
        res.repeat = res.missed > self.safety.max_missed or not bool(
            np.all(np.isfinite(e)))

    def abort(self):
        """Restore the last good theta and send the loop to the start."""
        if self.good is not None:
            self.set_theta(self.good)
        self.go_to_start(force=True)
