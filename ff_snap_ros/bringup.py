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
Launch-free bringup of the closed loop: in one process or as processes.

:func:`node_configs` turns a :class:`ff_snap_ros.core.experiment.Setup` into the
parameters and remaps of each node, so the ROS loop is configured from the
same object as the offline loop.  :class:`Bringup` then starts the nodes

* in-process: every node in this process, on one executor
  (EventsExecutor by default), or
* as processes: each node resolved as ``ros2 run`` resolves it (the ament
  index prefix of ``ff_snap_ros`` plus ``lib/ff_snap_ros/<exe>``), given a
  ``--params-file`` and remaps on its command line;

waits for discovery, runs the lockstep experiment through the plant's
``~/start`` service, and collects the logger's record of the run.
"""

from dataclasses import dataclass, field
import json
import os
import signal
import subprocess
import tempfile
import time

import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from ff_snap_ros import records
from ff_snap_ros.core import feedforward as ffm
from ff_snap_ros.core import methods as mth
from ff_snap_ros.core.errors import ConfigurationError
from ff_snap_ros.core import paper
from ff_snap_ros.nodes.common import (DATA_QOS, make_executor,
                                      matched_endpoints, spin_until)

__all__ = ['Bringup', 'NodeConfig', 'executable', 'node_configs',
           'write_params_file']

PACKAGE = 'ff_snap_ros'


@dataclass
class NodeConfig:
    """One node of the bringup: executable, name, parameters, remaps."""

    exe: str
    name: str
    params: dict
    remaps: dict = field(default_factory=dict)


def _model_params(model, prefix='model.'):
    return {prefix + 'm': model.m, prefix + 'k': list(model.k),
            prefix + 'zeta': list(model.zeta),
            prefix + 'omega': list(model.omega),
            prefix + 'viscous': model.viscous}


def node_configs(setup, method, theta=None, orders=ffm.DEFAULT_ORDERS,
                 output_dir='ff_snap_ros_runs', run_name=None,
                 preview=paper.PREVIEW,
                 timeout=10.0, injection=False):
    """
    Build the nodes, parameters and remaps that run ``method`` on ``setup``.

    Parameters
    ----------
    setup : ff_snap_ros.core.experiment.Setup
        The experiment.
    method : {'feedback', 'sampled', 'sampled_half', 'bd', 'mr'}
        Which feedforward runs.
    theta : array_like, shape (J, B), optional
        Default: physical theta of the nominal model.
    orders : sequence of int
        Basis derivative orders.
    output_dir, run_name : str
        Where the logger writes (run_name defaults to the method).
    preview : int
        trajectory_node's preview [samples].
    timeout : float
        Lockstep waits of the plant and of feedback_node [s, wall].
    injection : bool
        The data-driven ILC trial: feedback and logger see the reference at
        rest, while a second trajectory node feeds the real reference to
        the feedforward (so its basis functions are injected alone).

    Returns
    -------
    list of NodeConfig

    """
    m = mth.method(method)
    orders = ffm.check_orders(orders)
    common = dict(joints=list(setup.joints), ts=setup.ts)
    mv = setup.move
    traj = dict(common, substeps=setup.substeps, sync='measurement',
                preview=int(preview), moves=[float(m) for m in mv['moves']],
                scale=[float(s) for s in setup.scale],
                start=[float(s) for s in setup.start], v=mv['v'],
                a=mv['a'], j=mv['j'], d=mv['d'], dwell=mv['dwell'],
                start_delay=mv['delay'], repeat=int(mv['repeat']),
                quantize=bool(mv['quantize']))
    opts = setup.options
    plant = dict(common, substeps=setup.substeps, mode='lockstep',
                 input_timeout=float(timeout), samples=int(setup.samples),
                 autostart=False, command_transient_local=True,
                 mass_scale=[float(v) for v in setup.mass_scale],
                 frequency_scale=[float(v) for v in setup.frequency_scale],
                 initial_position=[float(s) for s in setup.start],
                 **_model_params(setup.plant))
    plant.update({'options.coulomb': float(opts.coulomb),
                  'options.saturation': (0.0 if opts.saturation == float(
                      'inf') else float(opts.saturation)),
                  'options.quantization': float(opts.quantization),
                  'options.noise_std': float(opts.noise_std),
                  'options.seed': int(opts.seed),
                  'options.delay': bool(opts.delay)})
    # feedback_node gives up on a late input before the plant does, so it
    # still answers sample k itself (with u_ff = 0) rather than be overtaken.
    fb = dict(common, use_feedforward=m.feedforward,
              input_timeout=float(timeout) / 2)
    for name, value in setup.controller.__dict__.items():
        fb['controller.' + name] = float(value)
    logger = dict(common, substeps=setup.substeps, output_dir=output_dir,
                  run_name=run_name or method, samples=int(setup.samples),
                  checkpoint_period=0.0)
    nodes = [NodeConfig('trajectory_node', 'trajectory_node', traj),
             NodeConfig('plant_simulator_node', 'plant_simulator_node',
                        plant),
             NodeConfig('feedback_node', 'feedback_node', fb),
             NodeConfig('logger_node', 'logger_node', logger)]
    if injection and not m.feedforward:
        raise ConfigurationError('an injection trial needs a feedforward method')
    if m.feedforward:
        th = setup.theta(orders) if theta is None else np.asarray(theta)
        th = ffm.check_theta(th, len(setup.joints), len(orders))
        ff = dict(common, differentiator=m.differentiator,
                  orders=list(orders),
                  theta=th.reshape(-1).tolist(), timed_output=False)
        remaps = {}
        if m.shift or injection:
            ff_traj = dict(traj)
            if m.shift:
                ff_traj['time_shift'] = m.shift * setup.ts
            nodes.append(NodeConfig(
                'trajectory_node', 'trajectory_ff', ff_traj,
                {'reference': 'reference_ff',
                 'reference_fine': 'reference_ff_fine'}))
            remaps = {'reference': 'reference_ff'}
        if injection:
            traj['moves'] = [0.0]
        nodes.append(NodeConfig('feedforward_node', 'feedforward_node', ff,
                                remaps))
    return nodes


def executable(exe):
    """Path of an executable as ``ros2 run ff_snap_ros <exe>`` finds it."""
    from ament_index_python.packages import get_package_prefix
    path = os.path.join(get_package_prefix(PACKAGE), 'lib', PACKAGE, exe)
    if not os.access(path, os.X_OK):
        raise FileNotFoundError('%s is not an executable of %s (looked in %s)'
                                % (exe, PACKAGE, path))
    return path


def _yaml_value(v):
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return '[' + ', '.join(_yaml_value(x) for x in v) + ']'
    raise TypeError('cannot write %r as a parameter' % (v,))


def write_params_file(path, name, params):
    """Write a ROS 2 ``--params-file`` for one node (arrays typed)."""
    lines = ['%s:' % name, '  ros__parameters:']
    for key, value in sorted(params.items()):
        if isinstance(value, (list, tuple)) and not value:
            continue            # the node's typed default is the empty list
        lines.append('    %s: %s' % (key, _yaml_value(value)))
    text = '\n'.join(lines) + '\n'
    records.atomic_write(path, lambda f: f.write(text.encode()))
    return path


def _parameters(params):
    out = []
    for key, value in params.items():
        if isinstance(value, (list, tuple)) and not value:
            continue
        if isinstance(value, list) and value and isinstance(value[0], float):
            value = [float(v) for v in value]
        out.append(Parameter(key, value=value))
    return out


class _Watcher(Node):
    """
    Bringup's own node: graph queries, service calls, progress.

    Progress is counted on the light ``joint_states`` topic: one
    measurement per sample.
    """

    def __init__(self, **kwargs):
        super().__init__('ff_snap_ros_bringup', **kwargs)
        self.periods = 0
        self.create_subscription(JointState, 'joint_states', self._on_y,
                                 DATA_QOS)

    def _on_y(self, msg):
        self.periods += 1


class Bringup:
    """
    Bring the loop up, run it, tear it down.

    Parameters
    ----------
    nodes : list of NodeConfig
    processes : bool
        One process per node (``ros2 run`` resolution) instead of one
        process for all.
    domain_id : int, optional
        ROS_DOMAIN_ID of the loop (default: the environment's).
    executor : {'events', 'single'}
    workdir : str, optional
        Where params files and process logs go (default: a temp folder).
    remaps : dict, optional
        Topic remaps applied to every node (and to the bringup's own
        watcher), e.g. ``{'effort_command': '/effort_controller/commands'}``;
        a node's own remaps take precedence.

    """

    def __init__(self, nodes, processes=False, domain_id=None,
                 executor='events', workdir=None, remaps=None):
        self.remaps = dict(remaps or {})
        self.configs = [NodeConfig(c.exe, c.name, c.params,
                                   {**self.remaps, **c.remaps})
                        for c in nodes]
        self.processes = processes
        self.domain_id = domain_id
        self.executor_kind = executor
        self.workdir = workdir or tempfile.mkdtemp(prefix='ff_snap_ros_')
        self.context = None
        self.nodes = {}
        self.procs = {}

    # -- start / stop ----------------------------------------------------------

    def __enter__(self):
        """Start everything."""
        self.start()
        return self

    def __exit__(self, *exc):
        """Stop everything."""
        self.stop()

    def start(self):
        """Create the nodes (or processes) and the watcher."""
        self.context = rclpy.Context()
        kw = {}
        if self.domain_id is not None:
            kw['domain_id'] = int(self.domain_id)
        rclpy.init(context=self.context, **kw)
        self.executor = make_executor(self.executor_kind, self.context)
        args = ['--ros-args']
        for a, b in self.remaps.items():
            args += ['-r', '%s:=%s' % (a, b)]
        self.watcher = _Watcher(context=self.context, cli_args=args)
        self.executor.add_node(self.watcher)
        if self.processes:
            self._start_processes()
        else:
            self._start_in_process()

    def _start_in_process(self):
        from ff_snap_ros.nodes.feedback_node import FeedbackNode
        from ff_snap_ros.nodes.feedforward_node import FeedforwardNode
        from ff_snap_ros.nodes.logger_node import LoggerNode
        from ff_snap_ros.nodes.plant_simulator_node import PlantSimulatorNode
        from ff_snap_ros.nodes.trajectory_node import TrajectoryNode
        classes = {'trajectory_node': TrajectoryNode,
                   'feedforward_node': FeedforwardNode,
                   'feedback_node': FeedbackNode,
                   'plant_simulator_node': PlantSimulatorNode,
                   'logger_node': LoggerNode}
        for cfg in self.configs:
            args = ['--ros-args', '-r', '__node:=%s' % cfg.name]
            for a, b in cfg.remaps.items():
                args += ['-r', '%s:=%s' % (a, b)]
            node = classes[cfg.exe](
                context=self.context, cli_args=args,
                parameter_overrides=_parameters(cfg.params))
            self.nodes[cfg.name] = node
            self.executor.add_node(node)

    def _start_processes(self):
        env = dict(os.environ)
        if self.domain_id is not None:
            env['ROS_DOMAIN_ID'] = str(int(self.domain_id))
        env['FF_SNAP_EXECUTOR'] = self.executor_kind
        for cfg in self.configs:
            pfile = write_params_file(
                os.path.join(self.workdir, cfg.name + '.yaml'), cfg.name,
                cfg.params)
            cmd = [executable(cfg.exe), '--ros-args', '-r',
                   '__node:=%s' % cfg.name, '--params-file', pfile]
            for a, b in cfg.remaps.items():
                cmd += ['-r', '%s:=%s' % (a, b)]
            log = open(os.path.join(self.workdir, cfg.name + '.log'), 'wb')
            self.procs[cfg.name] = (subprocess.Popen(
                cmd, env=env, stdout=log, stderr=subprocess.STDOUT), log)

    def stop(self):
        """Destroy the nodes (flushing the logger) or SIGINT the processes."""
        for name, node in self.nodes.items():
            hook = getattr(node, 'shutdown', None)
            if hook is not None:
                hook()
            self.executor.remove_node(node)
            node.destroy_node()
        self.nodes = {}
        for name, (proc, log) in self.procs.items():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for name, (proc, log) in self.procs.items():
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            log.close()
        self.procs = {}
        if self.context is not None:
            self.watcher.destroy_node()
            self.executor.shutdown()
            rclpy.try_shutdown(context=self.context)
            self.context = None

    # -- running ---------------------------------------------------------------

    def spin_until(self, done, timeout):
        """Spin the in-process executor until ``done()`` (or time out)."""
        return spin_until(self.executor, done, timeout)

    def check_processes(self):
        """Raise if a node process has died; its log tells why."""
        for name, (proc, _) in self.procs.items():
            if proc.poll() is not None:
                text = open(os.path.join(self.workdir, name + '.log'),
                            errors='replace').read()[-3000:]
                raise RuntimeError('%s exited with %s:\n%s'
                                   % (name, proc.returncode, text))

    def wait_for_graph(self, timeout=30.0):
        """Wait until every subscription of the loop is matched."""
        w = self.watcher
        expect = self._expected_graph()

        def ready():
            self.check_processes()
            return all(w.count_publishers(t) >= p and
                       w.count_subscribers(t) >= s
                       for t, (p, s) in expect.items()) and \
                all(self._service_ready(n) for n in self._services())
        if not self.spin_until(ready, timeout):
            state = {t: (w.count_publishers(t), w.count_subscribers(t))
                     for t in expect}
            raise TimeoutError('graph not ready after %.0f s: %s (expected %s)'
                               % (timeout, state, expect))
        self.wait_for_matches(timeout)

    def wait_for_matches(self, timeout=30.0):
        """
        Wait until every writer and reader of the loop has matched its peers.

        The graph shows that endpoints exist; samples only flow once each
        reader-writer pair has matched, which happens asynchronously and can
        lag by a second on a loaded machine (a whole lockstep run once went
        by before the logger matched the plant).  Every node reports its
        matched counts on ``~/matched``; for each topic every writer must
        see all the loop's readers of it, and every reader all its writers.
        """
        end = time.monotonic() + timeout
        while True:
            self.check_processes()
            reports = {c.name: json.loads(self.call(
                '/%s/matched' % c.name, timeout=timeout).message)
                for c in self.configs}
            reports['(bringup)'] = matched_endpoints(self.watcher)
            writers, readers = {}, {}
            for rep in reports.values():
                for t in rep['pub']:
                    writers[t] = writers.get(t, 0) + 1
                for t in rep['sub']:
                    readers[t] = readers.get(t, 0) + 1
            missing = []
            for name, rep in reports.items():
                for t, n in rep['pub'].items():
                    if n < readers.get(t, 0):
                        missing.append('%s writes %s: %d of %d readers'
                                       % (name, t, n, readers[t]))
                for t, n in rep['sub'].items():
                    if n < writers.get(t, 0):
                        missing.append('%s reads %s: %d of %d writers'
                                       % (name, t, n, writers[t]))
            if not missing:
                return
            if time.monotonic() > end:
                raise TimeoutError('loop not matched: %s'
                                   % '; '.join(missing))
            self.spin_until(lambda: False, 0.05)

    def _expected_graph(self):
        names = {c.name for c in self.configs}
        ff = 'feedforward_node' in names
        graph = {'/joint_states': (1, 4), '/effort_command': (1, 1),
                 '/output_fine': (1, 1), '/reference_fine': (1, 1),
                 '/reference': (1, 2 if ff else 1)}
        if ff:
            graph['/feedforward_stamped'] = (1, 2)
        if 'trajectory_ff' in names:
            graph['/reference'] = (1, 1)
            graph['/reference_ff'] = (1, 1)

        def resolved(topic):
            target = self.remaps.get(topic[1:], topic[1:])
            return target if target.startswith('/') else '/' + target
        return {resolved(t): v for t, v in graph.items()}

    def _services(self):
        out = ['/plant_simulator_node/start']
        out += ['/%s/reset' % c.name for c in self.configs
                if c.exe != 'plant_simulator_node']
        out += ['/%s/matched' % c.name for c in self.configs]
        return out

    def _service_ready(self, name):
        if not hasattr(self, '_clients'):
            self._clients = {}
        if name not in self._clients:
            self._clients[name] = self.watcher.create_client(Trigger, name)
        return self._clients[name].service_is_ready()

    def call(self, service, timeout=10.0):
        """Call a Trigger service and return its response."""
        self._service_ready(service)
        client = self._clients[service]
        if not self.spin_until(client.service_is_ready, timeout):
            raise TimeoutError('service %s not available' % service)
        fut = client.call_async(Trigger.Request())
        if not self.spin_until(fut.done, timeout):
            raise TimeoutError('service %s did not answer' % service)
        return fut.result()

    def reset(self):
        """Reset every node except the plant (the plant resets on start)."""
        for name in self._services()[1:]:
            if name.endswith('/reset'):
                self.call(name)

    def run(self, samples, timeout=600.0, progress=None):
        """
        Start the plant and spin until ``samples`` samples are measured.

        Returns the wall time of the run [s].
        """
        start_count = self.watcher.periods
        t0 = time.perf_counter()
        self.call('/plant_simulator_node/start')
        last = [0.0]

        def done():
            self.check_processes()
            n = self.watcher.periods - start_count
            if progress is not None and time.perf_counter() - last[0] > 0.5:
                last[0] = time.perf_counter()
                progress(n, samples)
            return n >= samples
        if not self.spin_until(done, timeout):
            raise TimeoutError('run did not complete: %d of %d periods'
                               % (self.watcher.periods - start_count,
                                  samples))
        return time.perf_counter() - t0

    def wait_for_file(self, path, newer_than, timeout=30.0):
        """Spin until ``path`` exists with an mtime after ``newer_than``."""
        def ok():
            self.check_processes()
            return os.path.exists(path) and os.path.getmtime(path) >= \
                newer_than
        if not self.spin_until(ok, timeout):
            raise TimeoutError('%s was not written' % path)
