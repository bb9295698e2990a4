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
``ros2 run ff_snap_ros loop``: a first look at the loop, live.

The five nodes as processes (:class:`ff_snap_ros.bringup.Bringup`), in
real time with the paper's parameters (D = one period, the loop under
``SCHED_FIFO`` as :data:`~ff_snap_ros.bringup.PRIORITIES` gives it where
the system allows), the paper's move repeated; one line a second: the
run's RMS and max of e(t) from the logger's ``tracking_error_rms``, the
samples missed by the nodes from ``/diagnostics``, and the CPU each node
process takes.  Ctrl-C (SIGINT) or ``--seconds`` stops it cleanly: every
node flushes, the logger writes its run (bag and JSON), and the files are
named.
"""

import argparse
import json
import math
import os
import signal
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState

from ff_snap_ros.core import experiment
from ff_snap_ros.core import methods

__all__ = ['LIVE_PERIOD', 'Monitor', 'main']

#: Seconds between two live lines.
LIVE_PERIOD = 1.0

#: Runs of the paper's move until Ctrl-C: about an hour, then the stage
#: rests at its start.
REPEAT = 4000

_SHORT = {'plant_simulator_node': 'plant', 'trajectory_node': 'trajectory',
          'feedforward_node': 'feedforward', 'feedback_node': 'feedback',
          'logger_node': 'logger'}


class Monitor(Node):
    """Read the live error and every node's /diagnostics for the lines."""

    def __init__(self, context):
        super().__init__('ff_snap_ros_loop', context=context)
        self.rms = self.peak = None
        self.reports = {}            # hardware_id -> {key: value}
        self.create_subscription(JointState, 'tracking_error_rms',
                                 self._on_rms, QoSProfile(depth=10))
        self.create_subscription(DiagnosticArray, '/diagnostics',
                                 self._on_diagnostics, QoSProfile(depth=50))

    def _on_rms(self, msg):
        self.rms, self.peak = max(msg.position), max(msg.effort)

    def _on_diagnostics(self, msg):
        for st in msg.status:
            self.reports[st.hardware_id] = {kv.key: kv.value
                                            for kv in st.values}

    def total(self, key):
        """Return the sum of a number over the nodes' latest reports."""
        return sum(int(float(r.get(key, 0))) for r in self.reports.values())

    def mismatches(self):
        """Return the messages refused as mismatched, over the nodes."""
        return sum(int(float(v)) for r in self.reports.values()
                   for k, v in r.items() if k.startswith('mismatch.'))


class CpuMeter:
    """CPU share of processes between two readings, from /proc."""

    def __init__(self, pids):
        self.pids = dict(pids)
        self.tick = os.sysconf('SC_CLK_TCK')
        self.last = self._read()

    def _read(self):
        out = {}
        for name, pid in self.pids.items():
            try:
                with open('/proc/%d/stat' % pid) as f:
                    fields = f.read().rsplit(')', 1)[1].split()
                out[name] = (int(fields[11]) + int(fields[12])) / self.tick
            except (OSError, IndexError, ValueError):
                out[name] = math.nan
        out[None] = time.monotonic()
        return out

    def shares(self):
        """Return ``{name: percent of one CPU}`` since the last call."""
        now = self._read()
        wall = max(now[None] - self.last[None], 1e-9)
        out = {name: 100.0 * (now[name] - self.last[name]) / wall
               for name in self.pids}
        self.last = now
        return out


def live_line(t, monitor, cpu):
    """Return one live line: e(t) so far, misses, mismatches, CPU."""
    if monitor.rms is None:
        err = 'e(t) RMS -'
    else:
        err = 'e(t) RMS %.3g rad, max %.3g' % (monitor.rms, monitor.peak)
    parts = ['t=%5.0f s' % t, err, 'missed %d' % monitor.total('missed')]
    bad = monitor.mismatches()
    if bad:
        parts.append('MISMATCH %d (see the node logs)' % bad)
    parts.append('cpu %% %s' % ', '.join(
        '%s %.0f' % (_SHORT.get(n, n), v) for n, v in cpu.items()))
    return ' | '.join(parts)


#: Rest before the first move [s]: the run the logger records begins a
#: moment after the loop's reset, before the move (the paper rests 0.05 s).
START_DELAY = 1.0

#: The logger's run while the processes start (no experiment).
START_RUN = 'start-up'


def configs(args, out):
    """
    Return the node configurations: the paper's loop in real time.

    The logger writes into ``out``; what it records while the processes
    start is the run ``start-up``, no experiment, until :func:`_begin`
    names the experiment's run.
    """
    from ff_snap_ros import bringup
    setup = experiment.paper_setup(
        n_joints=args.joints, actuation_delay=experiment.realtime_delay(),
        move=dict(repeat=_repeat(args.seconds), start_delay=START_DELAY))
    cfgs = bringup.node_configs(setup, args.method, output_dir=out,
                                run_name=START_RUN, realtime=True,
                                thread_priority=bringup.PRIORITIES)
    return setup, cfgs


def _begin(b, name):
    """
    Begin the experiment: reset the loop, then the logger's run ``name``.

    The loop's reset (the plant last, :meth:`Bringup.reset`) restarts it
    from one instant; the logger then closes what it had (the run
    ``start-up``) and records the experiment from its next period as the
    run ``name``.  Returns the run's file name.
    """
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    b.reset()
    client = AsyncParameterClient(b.watcher, 'logger_node')
    if not b.spin_until(client.services_are_ready, 30.0):
        raise TimeoutError('logger_node has no parameter services')
    done = client.set_parameters([Parameter('run_name', value=name)])
    if not b.spin_until(done.done, 30.0) or \
            not done.result().results[0].successful:
        raise RuntimeError('logger_node refused run_name %s' % name)
    return b.call('/logger_node/reset').message.rsplit(' ', 1)[-1]


def _repeat(seconds):
    """Return how often the move runs: for ``seconds``, or an hour."""
    if not seconds:
        return REPEAT
    one = experiment.paper_setup(move=dict(repeat=2)).reference.duration - \
        experiment.paper_setup().reference.duration
    return max(1, min(REPEAT, int(math.ceil(seconds / one))))


def parse(argv):
    """Return the command line's options."""
    p = argparse.ArgumentParser(
        prog='loop', description='The closed loop in real time, as five '
        'processes with the paper\'s parameters: one live line a second, '
        'Ctrl-C to stop (the run is written).')
    p.add_argument('--seconds', type=float, default=0.0,
                   help='stop after this long (0, the default: at Ctrl-C)')
    p.add_argument('--method', default='mr', choices=methods.NAMES,
                   help='feedforward method (default: %(default)s)')
    p.add_argument('--joints', type=int, default=1,
                   help='joints, each the paper\'s stage (default: 1)')
    p.add_argument('--out', default='ff_snap_ros_runs',
                   help='folder of the run files (default: %(default)s)')
    args = p.parse_args(argv)
    if args.seconds < 0 or args.joints < 1:
        p.error('--seconds must be >= 0 and --joints >= 1')
    args.out = os.path.abspath(args.out)
    return args


def main(argv=None):
    """Run the loop live until Ctrl-C or --seconds; return the exit code."""
    from ff_snap_ros import bringup
    args = parse(argv)
    logs = os.path.join(args.out, 'loop_logs')
    setup, cfgs = configs(args, args.out)
    print('ff_snap_ros loop: %s, %d joint(s), Ts %g ms, D %g ms, real time; '
          'node logs in %s' % (args.method, args.joints, setup.ts * 1e3,
                               setup.actuation_delay * 1e3, logs),
          flush=True)
    b = bringup.Bringup(cfgs, processes=True, workdir=logs)
    state = dict(code=0, stop=[], run=args.method)
    try:
        b.start()
        b.wait_for_graph(timeout=120.0)
        state['run'] = _begin(b, args.method)
        previous = signal.signal(signal.SIGINT,
                                 lambda *_: state['stop'].append('Ctrl-C'))
        try:
            _live(b, args, state)
        finally:
            signal.signal(signal.SIGINT, previous)
    except KeyboardInterrupt:            # Ctrl-C while starting
        state['stop'].append('Ctrl-C')
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)   # the stop completes
        b.stop()
    return _files(args.out, state)


def _live(b, args, state):
    """Print a line a second until a stop (or a node dies: code 1)."""
    stop = state['stop']
    monitor = Monitor(b.context)
    b.executor.add_node(monitor)
    cpu = CpuMeter({name: b.procs[name][0].pid for name in _SHORT
                    if name in b.procs})
    t0 = time.monotonic()
    next_line = t0 + LIVE_PERIOD
    while not stop:
        b.spin_until(lambda: bool(stop) or time.monotonic() >= next_line,
                     LIVE_PERIOD)
        try:
            b.check_processes()
        except RuntimeError as exc:
            print(exc, file=sys.stderr, flush=True)
            state['code'] = 1
            stop.append('a node stopped')
        if time.monotonic() >= next_line and not stop:
            print(live_line(time.monotonic() - t0, monitor, cpu.shares()),
                  flush=True)
            next_line += LIVE_PERIOD
        if args.seconds and time.monotonic() - t0 >= args.seconds:
            stop.append('--seconds')


def _files(out, state):
    """Name the run's files once the logger has written them."""
    name = state['run']
    bag, summary = os.path.join(out, name), os.path.join(out, name + '.json')
    if not (os.path.isdir(bag) and os.path.exists(summary)):
        print('the run was not written (%s, %s): see the node logs'
              % (bag, summary), file=sys.stderr, flush=True)
        return state['code'] or 1
    with open(summary) as f:
        s = json.load(f)
    print('stopped (%s): %d samples, e(t) RMS %.3g rad; bag %s (Foxglove, '
          'PlotJuggler, ros2 bag info), summary %s'
          % (state['stop'][0] if state['stop'] else 'done',
             s.get('samples', 0), s.get('all', {}).get('rms', math.nan),
             bag, summary), flush=True)
    return state['code']
