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
logger_node: records e(t) = r(t) - y(t) on the fine grid, and the loop.

Topics (relative, remappable; all in)
    ``reference_fine`` (JointTrajectory): exact r, r', r'' on the fine grid.
    ``output_fine`` (JointTrajectory): the plant's true y(t).
    ``joint_states`` (JointState): y[k].
    ``feedforward_stamped``, ``effort_command_stamped`` (JointState effort):
    u_ff[k] and u[k].

Files, per run, in ``output_dir`` (schema in :mod:`ff_snap_ros.records`):
``<run_name>.npz`` (data), ``<run_name>.json`` (summary: RMS and max of
e(t), on-sample and intersample RMS, RMS per reference phase) and
``<run_name>.png`` (e(t) with the phases shaded), in that order, so the
JSON's presence means the run is complete on disk.  All are written
atomically: when ``samples`` complete periods have been recorded, every
``checkpoint_period`` seconds while data arrives, on ``~/save``, on
``~/reset`` (if anything is unwritten; it then starts a new, empty run
named by the current ``run_name``) and on shutdown or Ctrl-C.  Nothing
recorded is lost.

A run's sample 0 is the first period for which both r(t) and y(t) arrived
after start-up or ``~/reset``; e(t) uses only periods that have both.
"""

import os

import numpy as np
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from ff_snap_ros import interfaces as itf
from ff_snap_ros import plots, records
from ff_snap_ros.core import metrics
from ff_snap_ros.nodes.base import FINE, LoopNode, TIMING
from ff_snap_ros.nodes.common import DATA_QOS
from ff_snap_ros.nodes.parameters import Param, ParameterTable

PARAMETERS = ParameterTable(
    TIMING, FINE,
    Param('output_dir', 'ff_snap_ros_runs', 'Folder of the run files.',
          read_only=False),
    Param('run_name', 'run', 'Base name of the run files; a change names '
          'the run that starts at the next ~/reset.', read_only=False),
    Param('samples', 0, 'Write the run when this many periods are complete'
          ' (0: never by count).', low=0, high=2 ** 31 - 1),
    Param('plot', True, 'Write the PNG plot with each save.',
          read_only=False),
    Param('checkpoint_period', 5.0, 'Checkpoint while data arrives [s, '
          'wall] (0: off).', low=0.0, high=86400.0),
)

#: The stamped per-sample inputs: record key, topic, JointState field.
VALUES = (('y', 'joint_states', 'position'),
          ('u_ff', 'feedforward_stamped', 'effort'),
          ('u', 'effort_command_stamped', 'effort'))


class LoggerNode(LoopNode):
    """Continuous-time error logger; see the module docstring."""

    NAME = 'logger_node'
    PARAMETERS = PARAMETERS

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.samples = self.params['samples']
        self._j = len(self.joints)
        qos = DATA_QOS
        self.create_subscription(JointTrajectory, 'reference_fine',
                                 self._on_ref_fine, qos)
        self.create_subscription(JointTrajectory, 'output_fine',
                                 self._on_out_fine, qos)
        for key, topic, fld in VALUES:
            self.create_subscription(
                JointState, topic,
                lambda m, key=key, fld=fld: self._on_values(m, key, fld),
                qos)
        self.create_service(Trigger, '~/save', self._on_save)
        period = self.params['checkpoint_period']
        if period > 0:
            self.create_timer(period, self._on_checkpoint,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.saved = []
        self._clear()

    @classmethod
    def endpoints(cls, params):
        """Publish nothing; read the fine grids and the stamped values."""
        return (), ('reference_fine', 'output_fine') + tuple(
            topic for _, topic, _ in VALUES)

    def _clear(self):
        # A run's file name is bound when the run starts: a later change of
        # run_name names the next run, never rewrites this one.
        self.run_name = self.get_parameter('run_name').value
        self.ref = {}          # k -> (N, J, 3)
        self.out = {}          # k -> (N, J)
        self.vals = {key: {} for key, _, _ in VALUES}
        self.first = None
        self.complete = 0
        self.dirty = False
        self.written_complete = False

    def _on_ref_fine(self, msg):
        try:
            k, vals = itf.unpack_fine(msg, self.joints, self.ts_ns,
                                      self.h_ns, derivatives=3)
        except itf.InterfaceError as exc:
            self.reject('reference_fine', exc)
            return
        self.ref[k] = np.transpose(vals, (0, 2, 1))      # (N, 3, J)
        self._arrived(k)

    def _on_out_fine(self, msg):
        try:
            k, vals = itf.unpack_fine(msg, self.joints, self.ts_ns,
                                      self.h_ns)
        except itf.InterfaceError as exc:
            self.reject('output_fine', exc)
            return
        self.out[k] = vals
        self._arrived(k)

    def _on_values(self, msg, key, field):
        try:
            k, v = itf.unpack_joint_values(msg, self.joints, self.ts_ns,
                                           field)
        except itf.InterfaceError as exc:
            self.reject(key, exc)
            return
        self.vals[key][k] = v
        self.dirty = True

    def _arrived(self, k):
        self.dirty = True
        if k in self.ref and k in self.out:
            if self.first is None or k < self.first:
                self.first = k
            self.complete += 1
            if self.samples and self.complete >= self.samples \
                    and not self.written_complete:
                self.written_complete = True
                self.save()

    # -- assembling and writing ----------------------------------------------

    def arrays(self):
        """Assemble the recorded run (see the schema); None if empty."""
        ks = sorted(k for k in self.ref if k in self.out)
        if not ks:
            return None
        k0 = ks[0]
        ks = [k for k in ks if k >= k0]
        n, jj = self.substeps, self._j
        rel = np.array(ks) - k0
        ref = np.stack([self.ref[k] for k in ks])      # (K, N, 3, J)
        out = np.stack([self.out[k] for k in ks])      # (K, N, J)
        t_fine = (rel[:, None] * self.ts
                  + np.arange(n)[None, :] * (self.ts / n)).reshape(-1)

        def fine(a):
            return np.transpose(a, (2, 0, 1)).reshape(jj, -1)

        r_fine = fine(ref[:, :, 0, :])
        v_fine = fine(ref[:, :, 1, :])
        a_fine = fine(ref[:, :, 2, :])
        y_fine = fine(out)
        per_k = {}
        for key, buf in self.vals.items():
            a = np.full((jj, len(ks)), np.nan)
            for i, k in enumerate(ks):
                if k in buf:
                    a[:, i] = buf[k]
            per_k[key] = a
        return dict(joints=np.array(self.joints), ts=self.ts,
                    substeps=n, first_index=k0, k=rel, t=rel * self.ts,
                    t_fine=t_fine, r_fine=r_fine, v_fine=v_fine,
                    a_fine=a_fine, y_fine=y_fine, e_fine=r_fine - y_fine,
                    phase=metrics.classify_phases(v_fine, a_fine), **per_k)

    def summary(self, data):
        """Compute the JSON summary of a run's arrays."""
        s = metrics.summarize(data['t_fine'], data['e_fine'],
                              self.substeps, data['phase'])
        s['samples'] = int(data['k'].size)
        s['joint_names'] = list(self.joints)
        s['first_index'] = int(data['first_index'])
        s['gaps'] = int(data['k'][-1] + 1 - data['k'].size)
        return s

    def save(self):
        """
        Write the current run (NPZ, PNG, JSON) atomically; paths or [].

        A failed write (e.g. an unwritable ``output_dir``) is logged and
        keeps the data in memory, marked unwritten, for the next save.
        """
        try:
            return self._save()
        except OSError as exc:
            self.dirty = True
            self.get_logger().error('could not write the run: %s' % exc)
            return []

    def _save(self):
        data = self.arrays()
        if data is None:
            return []
        folder = self.get_parameter('output_dir').value
        name = self.run_name
        base = os.path.join(folder, name)
        paths = [records.save_run(base + '.npz', **data)]
        self.dirty = False
        if self.get_parameter('plot').value:
            try:
                paths.append(plots.errors(
                    base + '.png', data['t_fine'],
                    {j: data['e_fine'][i] for i, j in enumerate(
                        self.joints)}, data['phase'][0],
                    title='e(t): %s' % name))
            except Exception as exc:   # a plot must never cost the data
                self.get_logger().error('plot failed: %s' % exc)
        # The summary comes last: its presence means the run is on disk.
        paths.append(records.save_json(base + '.json', self.summary(data)))
        self.saved = paths
        self.get_logger().info('wrote %s (%d samples)'
                               % (base, data['k'].size))
        return paths

    def _on_checkpoint(self):
        if self.dirty:
            self.save()

    def _on_save(self, request, response):
        paths = self.save()
        response.success = bool(paths)
        response.message = ' '.join(paths) if paths else 'nothing recorded'
        return response

    def on_reset(self):
        """Save what is unwritten and start a new, empty run."""
        paths = self.save() if self.dirty else []
        self._clear()
        return 'saved %s; new run' % ' '.join(paths) if paths else 'new run'

    def on_shutdown(self):
        """Flush the recorded run when the node stops."""
        if self.dirty:
            self.save()


def main(args=None):
    """Run logger_node."""
    return LoggerNode.main(args)


if __name__ == '__main__':
    raise SystemExit(main())
