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
import importlib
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
from rclpy.task import Future
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from ff_snap_ros.recording import records
from ff_snap_ros.core import control as ctl
from ff_snap_ros.core import feedforward as ffm
from ff_snap_ros.core import methods as mth
from ff_snap_ros.core import paper
from ff_snap_ros.core.errors import ConfigurationError
from ff_snap_ros.nodes import scheduling
from ff_snap_ros.nodes.base import WAIT_LIMIT
from ff_snap_ros.nodes.common import (DATA_QOS, make_executor,
                                      matched_endpoints, spin_until,
                                      spin_while)

__all__ = ['Bringup', 'NODES', 'NodeConfig', 'NodeKind', 'executable',
           'node_configs', 'write_params_file']

PACKAGE = 'ff_snap_ros'


@dataclass(frozen=True)
class NodeKind:
    """
    One executable of the loop: the one row bringup knows it by.

    Attributes
    ----------
    exe : str
        Executable name (``ros2 run ff_snap_ros <exe>``).
    cls : str
        ``module:Class`` of its :class:`ff_snap_ros.nodes.base.LoopNode`.
    reset_before_run : bool
        :meth:`Bringup.reset` calls its ``~/reset`` first (the plant:
        last, and only in real time; in lockstep it resets itself on
        ``~/start``).
    services : tuple of str
        Its own services besides ``~/reset`` and ``~/matched``.

    """

    exe: str
    cls: str
    reset_before_run: bool = True
    services: tuple = ()

    def node_class(self):
        """Import and return the node class."""
        module, name = self.cls.split(':')
        return getattr(importlib.import_module(module), name)


#: The loop's nodes.  A node that joins the loop is one row here (and its
#: console script in setup.py).
NODES = {k.exe: k for k in (
    NodeKind('trajectory_node',
             'ff_snap_ros.nodes.trajectory_node:TrajectoryNode'),
    NodeKind('feedforward_node',
             'ff_snap_ros.nodes.feedforward_node:FeedforwardNode'),
    NodeKind('feedback_node', 'ff_snap_ros.nodes.feedback_node:FeedbackNode'),
    NodeKind('plant_simulator_node',
             'ff_snap_ros.nodes.plant_simulator_node:PlantSimulatorNode',
             reset_before_run=False, services=('start',)),
    NodeKind('logger_node', 'ff_snap_ros.nodes.logger_node:LoggerNode',
             services=('save',)),
)}


#: ``SCHED_FIFO`` priorities for the loop in real time (``node_configs(
#: thread_priority=PRIORITIES)``): :data:`.nodes.scheduling.PRIORITIES`.
PRIORITIES = scheduling.PRIORITIES


@dataclass
class NodeConfig:
    """One node of the bringup: executable, name, parameters, remaps."""

    exe: str
    name: str
    params: dict
    remaps: dict = field(default_factory=dict)

    def __post_init__(self):
        """Check the parameters against the node's table (no drift)."""
        table = NODES[self.exe].node_class().PARAMETERS
        self.params = table.check(self.params)

    @property
    def kind(self):
        """Return the :class:`NodeKind` of this node."""
        return NODES[self.exe]

    def all_params(self):
        """Return every parameter: the defaults, overridden by ours."""
        table = self.kind.node_class().PARAMETERS
        values = {}
        for p in table:
            values[p.name] = self.params[p.name] if p.name in self.params \
                else p.default_for(values)
        return values


def node_configs(setup, method, theta=None, orders=ffm.DEFAULT_ORDERS,
                 output_dir='ff_snap_ros_runs', run_name=None,
                 preview=paper.PREVIEW, timeout=10.0, injection=False,
                 realtime=False, fine_layout='compact',
                 fine_batch=paper.FINE_BATCH, reference_batch=None,
                 thread_priority=0, actuation='synchronous', wait_limit=WAIT_LIMIT.default):
    """
    Return the :class:`NodeConfig` list that runs ``method`` on ``setup``.

    Every parameter is checked against the node's table
    (:meth:`NodeConfig.__post_init__`): a name the node does not declare is
    an error here, not a silently ignored value there.

    Parameters
    ----------
    setup : ff_snap_ros.core.experiment.Setup
        The experiment.
    method : str
        A name in :data:`ff_snap_ros.core.methods.METHODS`.
    theta : array_like, shape (J, B), optional
        Default: physical theta of the nominal model (not used by a model
        inversion, 'ptc', whose feedforward_node gets the nominal model).
    orders : sequence of int
        Basis derivative orders.
    output_dir, run_name : str
        Where the logger writes (run_name defaults to the method).
    preview, timeout, wait_limit : int, float, float
        trajectory_node's preview [samples]; lockstep: the plant's waits
        before it says so, and gives up [s] (feedback's: half; LockstepWait).
    injection : bool
        The data-driven ILC trial: feedback and logger see the reference at
        rest, while a second trajectory node feeds the real reference to
        the feedforward (so its basis functions are injected alone).
    realtime, actuation : bool, str
        Run on the wall clock instead of in lockstep; then 'synchronous'
        or 'on_arrival' actuation (:meth:`_Run.of`).
    fine_layout, fine_batch : str, int
        The fine-grid topics' layout and periods per message, for the three
        nodes that write or read them (docs/interfaces.md).
    reference_batch : int, optional
        trajectory_node's samples per reference message (8 lockstep, 1 RT).
    thread_priority : int or dict
        ``SCHED_FIFO`` priority of the four loop nodes (0: the normal
        scheduler), or ``{exe: priority}`` such as :data:`PRIORITIES`; the
        logger keeps the normal scheduler.

    """
    run = _Run.of(setup, method, orders, realtime, (timeout, wait_limit),
                  injection, thread_priority, fine_layout, fine_batch, actuation)
    traj = _trajectory_params(run, preview, reference_batch)
    plant, fb = _plant_params(run), _feedback_params(run)
    logger = _logger_params(run, output_dir, run_name)
    nodes = [NodeConfig('trajectory_node', 'trajectory_node', dict(
        traj, moves=[0.0]) if injection else traj),
             NodeConfig('plant_simulator_node', 'plant_simulator_node', plant),
             NodeConfig('feedback_node', 'feedback_node', fb),
             NodeConfig('logger_node', 'logger_node', logger)]
    if run.method.feedforward:
        nodes += _feedforward_nodes(run, traj, theta)
    return nodes


@dataclass
class _Run:
    """What every node's parameters of one :func:`node_configs` share."""

    setup: object
    method: mth.Method
    orders: tuple
    realtime: bool
    timeout: tuple          # (input_timeout, lockstep_wait_limit), as given
    injection: bool
    priorities: dict
    fine: dict              # the fine-grid topics' substeps, layout, batch
    actuation: str

    @classmethod
    def of(cls, setup, method, orders, realtime, timeout, injection,
           thread_priority, fine_layout, fine_batch, actuation):
        """
        Check and complete the arguments of :func:`node_configs`.

        ``realtime``: trajectory_node on its phase-locked timer, the plant
        in real time (inputs held from their arrival; volatile commands),
        feedback_node without waiting (``input_timeout`` 0); the logger
        still closes the run after ``setup.samples`` periods.  A
        ``thread_priority`` number is one for all four loop nodes
        (trajectory, feedforward, feedback, plant; 0: the normal
        scheduler); the logger keeps the normal scheduler: it records, it
        is no part of the loop's deadlines.  ``actuation`` (real time):
        'synchronous', u[k] acts at ``k Ts + setup.actuation_delay``, which
        must then be > 0, or 'on_arrival', each command when it arrives.

        Raises
        ------
        ConfigurationError
            Among others: an actuation delay that makes the nominal loop
            unstable (the message names the largest stable one), or none
            in a synchronous real-time loop.

        """
        m = mth.method(method)
        orders = ffm.check_orders(orders)
        if injection and not m.feedforward:
            raise ConfigurationError('an injection trial needs a feedforward '
                                     'method')
        _check_actuation(setup, realtime, actuation)
        if not isinstance(thread_priority, dict):
            thread_priority = dict.fromkeys(PRIORITIES, int(thread_priority))
        return cls(setup, m, orders, realtime, timeout, injection,
                   thread_priority, dict(substeps=setup.substeps,
                                         fine_layout=fine_layout,
                                         fine_batch=int(fine_batch)),
                   actuation)

    @property
    def common(self):
        """Return the parameters of every node: joints and Ts."""
        return dict(joints=list(self.setup.joints), ts=self.setup.ts)

    def loop(self, exe):
        """Return the parameters of one of the loop's own nodes."""
        # The logger has only ``common``.
        return dict(self.common,
                    thread_priority=int(self.priorities.get(exe, 0)))


def _trajectory_params(run, preview, reference_batch):
    """
    Return trajectory_node's parameters (the reference it plays).

    ``reference_batch`` None: the node's default, ``paper.BLOCK`` (an
    eighth of the reference messages, and in real time an eighth of
    trajectory_node's wakes; a goal takes effect up to 7 samples later
    than with 1).
    """
    if reference_batch is None:
        reference_batch = paper.BLOCK
    setup = run.setup
    traj = dict(run.loop('trajectory_node'), **run.fine,
                actuation_delay=setup.compensation,
                sync='timer' if run.realtime else 'measurement',
                preview=int(preview), reference_batch=int(reference_batch),
                scale=list(setup.scale),
                start=list(setup.start), **setup.move)
    _per_joint(traj, ('scale', 'start'))
    return traj


def _plant_params(run):
    """Return plant_simulator_node's parameters (model, options, mode)."""
    from ff_snap_ros.nodes import plant_simulator_node
    setup = run.setup
    plant = dict(run.loop('plant_simulator_node'), **run.fine,
                 mode='realtime' if run.realtime else 'lockstep',
                 actuation_delay=setup.actuation_delay,
                 actuation=run.actuation,
                 input_timeout=float(run.timeout[0]),
                 lockstep_wait_limit=float(run.timeout[1]),
                 samples=int(setup.samples),
                 autostart=False, command_transient_local=False,
                 mass_scale=list(setup.mass_scale),
                 frequency_scale=list(setup.frequency_scale),
                 initial_position=list(setup.start),
                 **plant_simulator_node.MODEL.values_of(setup.plant),
                 **plant_simulator_node.OPTIONS.values_of(setup.options))
    _per_joint(plant, ('mass_scale', 'frequency_scale', 'initial_position'))
    if run.injection:
        plant['max_effort'] = _INJECTION_EFFORT
    return plant


#: An injection trial's plausibility limits.  A gradient trial injects a
#: basis function with theta = 1: efforts and positions far beyond a
#: stage's, but the loop is linear and the trial is a measurement of it,
#: so the limits are lifted for it alone.
_INJECTION_EFFORT = 1e12
_INJECTION_POSITION = 1e15


def _feedback_params(run):
    """Return feedback_node's parameters (controller, waits, limits)."""
    from ff_snap_ros.nodes import feedback_node
    # feedback_node gives up on a late input (lockstep: only after the wait
    # limit) before the plant does, so it still answers sample k itself
    # (with u_ff = 0) rather than be overtaken.
    # In real time a command for a measurement two periods old would act
    # later than K's phase margin allows: skipped and counted instead (the
    # node's default); a lockstep measurement is stamped on the simulated
    # clock, so its age on the node's clock means nothing: off.
    fb = dict(run.loop('feedback_node'),
              use_feedforward=run.method.feedforward,
              input_timeout=0.0 if run.realtime else float(run.timeout[0]) / 2,
              lockstep_wait_limit=float(run.timeout[1]) / 2,
              max_measurement_age=(feedback_node.STALE_PERIODS * run.setup.ts
                                   if run.realtime else 0.0),
              **feedback_node.CONTROLLER.values_of(run.setup.controller))
    if run.injection:
        fb['max_effort'] = _INJECTION_EFFORT
        fb['position_limit'] = _INJECTION_POSITION
    return fb


def _logger_params(run, output_dir, run_name):
    """Return logger_node's parameters (where and what it writes)."""
    return dict(run.common, **run.fine, output_dir=output_dir,
                run_name=run_name or run.method.name,
                samples=int(run.setup.samples), npz=not run.realtime)


def _feedforward_nodes(run, traj, theta):
    """
    Return feedforward_node's config, after its own trajectory_node's.

    A shifted method (or an injection trial) has a second trajectory node
    that feeds the feedforward alone on ``reference_ff``.
    """
    from ff_snap_ros.nodes import feedforward_node
    m, setup, orders = run.method, run.setup, run.orders
    if m.inversion is not None:
        # The whole u_ff from the nominal model (no basis, no theta).
        ff = dict(run.loop('feedforward_node'), inversion=m.inversion,
                  timed_output=False,
                  **feedforward_node.MODEL.values_of(setup.nominal))
    else:
        th = setup.theta(orders) if theta is None else np.asarray(theta)
        th = ffm.check_theta(th, len(setup.joints), len(orders))
        ff = dict(run.loop('feedforward_node'),
                  differentiator=m.differentiator, orders=list(orders),
                  theta=th.reshape(-1).tolist(), timed_output=False)
    nodes, remaps = [], {}
    if m.shift or run.injection:
        nodes.append(NodeConfig(
            'trajectory_node', 'trajectory_ff',
            dict(traj, time_shift=m.shift * setup.ts),
            {'reference': 'reference_ff',
             'actuation_reference': 'actuation_reference_ff',
             'reference_fine': 'reference_ff_fine'}))
        remaps = {'actuation_reference': 'actuation_reference_ff'}
    nodes.append(NodeConfig('feedforward_node', 'feedforward_node', ff,
                            remaps))
    return nodes


def _check_actuation(setup, realtime, actuation):
    """Refuse an actuation the loop cannot have (see :func:`node_configs`)."""
    if actuation not in ('synchronous', 'on_arrival'):
        raise ConfigurationError("actuation must be 'synchronous' or "
                                 "'on_arrival', got %r" % (actuation,))
    if realtime and actuation == 'synchronous' and \
            not setup.actuation_delay > 0:
        raise ConfigurationError(
            'a synchronous real-time loop needs setup.actuation_delay > 0 '
            '(u[k] is computed from y[k]; experiment.realtime_delay is the '
            "measured default), or actuation='on_arrival'")
    if setup.actuation_delay > 0:
        b, a = ctl.design(setup.controller, setup.ts)
        ctl.check_delay(setup.nominal, b, a, setup.ts,
                        setup.actuation_delay)


def _per_joint(params, names):
    """Drop the empty per-joint lists: the node's default fills them."""
    for name in names:
        if not params[name]:
            del params[name]


def executable(exe):
    """Path of an executable as ``ros2 run ff_snap_ros <exe>`` finds it."""
    from ament_index_python.packages import get_package_prefix
    path = os.path.join(get_package_prefix(PACKAGE), 'lib', PACKAGE, exe)
    if not os.access(path, os.X_OK):
        raise FileNotFoundError('%s is not an executable of %s (looked in %s)'
                                % (exe, PACKAGE, path))
    return path


def write_params_file(path, exe, params, node='/**'):
    """
    Write a ROS 2 ``--params-file`` for one node of kind ``exe``.

    Under the ``/**`` wildcard by default, so the node reads it whatever
    its name or namespace; values are checked against the node's table.
    """
    text = NODES[exe].node_class().PARAMETERS.yaml(params, node=node)
    records.atomic_write(path, lambda f: f.write(text.encode()))
    return path


def _parameters(params):
    return [Parameter(key, value=value) for key, value in params.items()]


class _Watcher(Node):
    """
    Bringup's own node: graph queries, service calls, progress.

    Progress is counted on the light ``joint_states`` topic: one
    measurement per sample, taken as bytes (a raw subscription) since
    only their number matters: no message is built for it.
    """

    def __init__(self, **kwargs):
        super().__init__('ff_snap_ros_bringup', **kwargs)
        self.periods = 0
        self.target = None           # (periods, future) of Bringup.run
        self.create_subscription(JointState, 'joint_states', self._on_y,
                                 DATA_QOS, raw=True)

    def _on_y(self, msg):
        self.periods += 1
        if self.target is not None and self.periods >= self.target[0]:
            if not self.target[1].done():
                self.target[1].set_result(self.periods)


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
        Where params files and process logs go, made if missing
        (default: a temp folder).
    remaps : dict, optional
        Topic remaps applied to every node (and to the bringup's own
        watcher), e.g. ``{'effort_command': '/effort_controller/commands'}``;
        a node's own remaps take precedence.
    prefix : dict, optional
        Node name -> command prefix of that node's process (processes
        only), e.g. ``{'plant_simulator_node': ['ip', 'netns', 'exec',
        'robot']}`` starts the plant in another network namespace: another
        host, as far as DDS can tell (docs/interfaces.md, "Two hosts on one
        machine").
    env : dict, optional
        Node name -> environment variables of that node's process, over
        this process's environment (processes only); a value of None
        removes the variable.

    """

    def __init__(self, nodes, processes=False, domain_id=None,
                 executor='events', workdir=None, remaps=None, prefix=None,
                 env=None):
        self.remaps = dict(remaps or {})
        self.configs = [NodeConfig(c.exe, c.name, c.params,
                                   {**self.remaps, **c.remaps})
                        for c in nodes]
        names = {c.name for c in self.configs}
        self.prefix = {n: [str(a) for a in p]
                       for n, p in (prefix or {}).items()}
        self.env = {n: dict(e) for n, e in (env or {}).items()}
        for what, per_node in (('prefix', self.prefix), ('env', self.env)):
            unknown = sorted(set(per_node) - names)
            if unknown:
                raise ConfigurationError('%s for nodes the bringup does not '
                                         'start: %s (nodes: %s)'
                                         % (what, unknown, sorted(names)))
            if per_node and not processes:
                raise ConfigurationError('%s applies to node processes: '
                                         'set processes=True' % what)
        self.processes = processes
        self.domain_id = domain_id
        self.executor_kind = executor
        self.workdir = workdir or tempfile.mkdtemp(prefix='ff_snap_ros_')
        os.makedirs(self.workdir, exist_ok=True)
        self.context = None
        self.nodes = {}
        self.procs = {}
        self._cmds = {}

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
        for cfg in self.configs:
            args = ['--ros-args', '-r', '__node:=%s' % cfg.name]
            for a, b in cfg.remaps.items():
                args += ['-r', '%s:=%s' % (a, b)]
            node = cfg.kind.node_class()(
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
                os.path.join(self.workdir, cfg.name + '.yaml'), cfg.exe,
                cfg.params)
            cmd = self.prefix.get(cfg.name, []) + [
                executable(cfg.exe), '--ros-args', '-r',
                '__node:=%s' % cfg.name, '--params-file', pfile]
            for a, b in cfg.remaps.items():
                cmd += ['-r', '%s:=%s' % (a, b)]
            node_env = dict(env)
            for key, value in self.env.get(cfg.name, {}).items():
                if value is None:
                    node_env.pop(key, None)
                else:
                    node_env[key] = str(value)
            self._cmds[cfg.name] = (cmd, node_env)
            self._spawn(cfg.name)

    def _spawn(self, name, extra=()):
        cmd, env = self._cmds[name]
        cmd = list(cmd) + list(extra)
        log = open(os.path.join(self.workdir, name + '.log'), 'ab')
        self.procs[name] = (subprocess.Popen(
            cmd, env=env, stdout=log, stderr=subprocess.STDOUT), log)

    def kill(self, name):
        """SIGKILL one node's process (a crash, for the restart tests)."""
        proc, log = self.procs.pop(name)
        proc.kill()
        proc.wait()
        log.close()

    def restart(self, name, extra=()):
        """Start a killed node's process again, as before (plus ``extra``)."""
        self._spawn(name, extra)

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
                '/%s/matched' % c.name, timeout=timeout, resend=2.0).message)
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

    def _resolved(self, topic, remaps):
        target = remaps.get(topic, topic)
        return target if target.startswith('/') else '/' + target

    def _expected_graph(self):
        """Writers and readers per topic, from every node's endpoints."""
        graph = {}
        for cfg in self.configs:
            pubs, subs = cfg.kind.node_class().endpoints(cfg.all_params())
            for topics, side in ((pubs, 0), (subs, 1)):
                for t in topics:
                    count = graph.setdefault(
                        self._resolved(t, cfg.remaps), [0, 0])
                    count[side] += 1
        # The bringup's own watcher reads the measurement.
        graph.setdefault(self._resolved('joint_states', self.remaps),
                         [0, 0])[1] += 1
        return {t: tuple(v) for t, v in graph.items()}

    def _services(self):
        out = []
        for cfg in self.configs:
            for srv in ('reset', 'matched') + cfg.kind.services:
                out.append('/%s/%s' % (cfg.name, srv))
        return out

    def _service_ready(self, name):
        if not hasattr(self, '_clients'):
            self._clients = {}
        if name not in self._clients:
            self._clients[name] = self.watcher.create_client(Trigger, name)
        return self._clients[name].service_is_ready()

    def call(self, service, timeout=10.0, resend=None):
        """
        Call a Trigger service and return its response.

        ``resend`` [s], for a query that may be asked twice (``~/matched``):
        the request is sent again every ``resend`` seconds until one is
        answered or ``timeout`` has passed.  A service whose server has just
        matched the client can drop the first request (its reply writer not
        yet matched with the client's reader): a clean-clone CI run once
        waited 60 s for an answer that never came.  An action (``~/reset``,
        ``~/start``) is sent once.
        """
        self._service_ready(service)
        client = self._clients[service]
        end = time.monotonic() + timeout
        if not self.spin_until(client.service_is_ready, timeout):
            raise TimeoutError('service %s not available' % service)
        pending = []
        try:
            while True:
                pending.append(client.call_async(Trigger.Request()))
                left = end - time.monotonic()
                step = left if resend is None else min(resend, left)
                if self.spin_until(lambda: any(f.done() for f in pending),
                                   max(step, 0.0)):
                    return next(f for f in pending if f.done()).result()
                if time.monotonic() >= end or resend is None:
                    raise TimeoutError('service %s did not answer in %.0f s'
                                       ' (%d requests)' % (service, timeout,
                                                           len(pending)))
        finally:
            for f in pending:
                if not f.done():
                    client.remove_pending_request(f)

    def reset(self, timeout=10.0):
        """
        Reset the loop for a run: every node that wants it, the plant last.

        A lockstep plant resets itself on ``~/start`` (:meth:`run`).  A
        real-time plant runs on: it is reset last, so that its new epoch
        (the plant back at its initial state) restarts the whole loop
        from one instant whatever the other nodes did meanwhile
        (trajectory_node its reference, feedback_node K, the logger a new
        run; docs/interfaces.md, "Restarts").  Reset first, the plant would
        move on the new run while the other resets still came in, each a
        jump of its own.  ``timeout`` is per service call [s].
        """
        plants = []
        for cfg in self.configs:
            if cfg.kind.reset_before_run:
                self.call('/%s/reset' % cfg.name, timeout=timeout)
            elif cfg.exe == 'plant_simulator_node' and \
                    cfg.all_params()['mode'] == 'realtime':
                plants.append(cfg.name)
        for name in plants:
            self.call('/%s/reset' % name, timeout=timeout)

    def run(self, samples, timeout=600.0, progress=None):
        """
        Start the plant and spin until ``samples`` samples are measured.

        Returns the wall time of the run [s].
        """
        start_count = self.watcher.periods
        t0 = time.perf_counter()
        reached = Future()
        failed = []
        self.watcher.target = (start_count + samples, reached)

        def tick():
            # Every 0.5 s, from the executor's loop: progress, the
            # processes, the timeout.
            if progress is not None:
                progress(self.watcher.periods - start_count, samples)
            try:
                self.check_processes()
            except RuntimeError as exc:
                failed.append(exc)
            if time.perf_counter() - t0 > timeout:
                failed.append(TimeoutError(
                    'run did not complete: %d of %d periods'
                    % (self.watcher.periods - start_count, samples)))
        try:
            self.call('/plant_simulator_node/start')
            # The executor runs in its own loop and returns as soon as the
            # watcher counts the last sample (the future), or a check fails.
            spin_while(self.executor, self.watcher, lambda: not failed,
                       period=0.5, until=reached, tick=tick)
        finally:
            self.watcher.target = None
        if failed:
            raise failed[0]
        return time.perf_counter() - t0

    def wait_for_file(self, path, newer_than, timeout=30.0):
        """Spin until ``path`` exists with an mtime after ``newer_than``."""
        def ok():
            self.check_processes()
            return os.path.exists(path) and os.path.getmtime(path) >= \
                newer_than
        if not self.spin_until(ok, timeout):
            raise TimeoutError('%s was not written' % path)
