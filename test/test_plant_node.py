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

"""plant_simulator_node over real DDS against the offline model."""

import subprocess

from ff_snap_ros import bringup
from ff_snap_ros.wire import layouts as itf
from ff_snap_ros.core import plant as pl
from ff_snap_ros.nodes.plant_simulator_node import PlantSimulatorNode
import numpy as np
import pytest
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from rosutil import plant_exit, Probe, spin, spin_for, stop_process
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

pytestmark = pytest.mark.ros
TS_NS = 5_000_000
H_NS = 250_000
JOINTS = ['x', 'y']
# These tests read output_fine message by message: the self-describing
# layout, one period a message (test_lockstep_matches_offline_model runs the
# default compact batches too).
PARAMS = dict(joints=JOINTS, mode='lockstep', autostart=False, samples=0,
              input_timeout=5.0,
              mass_scale=[1.0, 1.2], frequency_scale=[1.0, 0.9],
              initial_position=[0.0, 0.3], fine_layout='trajectory',
              fine_batch=1)


def scripted(k):
    return np.array([0.01 * np.sin(0.1 * k), -0.02 * np.cos(0.07 * k)])


def offline(n):
    sims = [pl.PlantSimulator(pl.ModalModel().scaled(mass=ms, frequency=fs),
                              5e-3, 20, x0=[p0, 0, 0, 0])
            for ms, fs, p0 in ((1.0, 1.0, 0.0), (1.2, 0.9, 0.3))]
    plants = pl.JointPlants(sims)
    ys, fine = [], []
    for k in range(n):
        ys.append(plants.measure())
        fine.append(plants.step(scripted(k)).T.copy())
    return np.array(ys), np.array(fine)


class Driver:
    """Answers every measurement y[k] with the scripted u[k]."""

    def __init__(self, probe, topic='effort_command', stop_at=None,
                 skip=()):
        self.probe, self.y, self.stop_at, self.skip = probe, {}, stop_at, skip
        self.pub = probe.publisher(Float64MultiArray, topic)
        self.bad = []

    def __call__(self, msg):
        k, y = itf.unpack_joint_values(msg, JOINTS, TS_NS)
        self.y[k] = y
        if self.stop_at is not None and len(self.y) > self.stop_at:
            return
        for bad in self.bad:      # rejected first, must change nothing
            self.pub.publish(bad)
        if k not in self.skip:
            self.pub.publish(itf.pack_command(scripted(len(self.y) - 1)))


def bring_up(ctx, executor, params, topics=None):
    node = PlantSimulatorNode(context=ctx, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()])
    probe = Probe(ctx)
    executor.add_node(node)
    executor.add_node(probe)
    return node, probe


def start(executor, probe, name='/plant_simulator_node/start'):
    cli = probe.create_client(Trigger, name)
    spin(executor, cli.service_is_ready, 30)
    fut = cli.call_async(Trigger.Request())
    spin(executor, fut.done)
    assert fut.result().success


def fine_values(msgs):
    """(periods, N, J) from fine-grid messages of either layout."""
    if not msgs:
        return np.zeros((0, TS_NS // H_NS, len(JOINTS)))
    return np.concatenate([itf.unpack_fine(m, JOINTS, TS_NS, H_NS)[1]
                           for m in msgs]).reshape(-1, TS_NS // H_NS,
                                                   len(JOINTS))


@pytest.mark.parametrize('layout,batch', [('trajectory', 1), ('compact', 8),
                                          ('compact', 7)])
def test_lockstep_matches_offline_model(ros, executor, layout, batch):
    ctx, _ = ros
    node, probe = bring_up(ctx, executor, dict(
        PARAMS, samples=120, fine_layout=layout, fine_batch=batch))
    drv = Driver(probe)
    probe.create_subscription(JointState, 'joint_states', drv, 200)
    fine = probe.listen(itf.FINE_TYPES[layout], 'output_fine')
    clock = probe.listen(Clock, '/clock', qos=10)
    spin(executor, lambda: probe.matched('/effort_command', subscribers=1)
         and probe.matched('/joint_states', publishers=1))
    start(executor, probe)
    spin(executor, lambda: len(fine_values(fine)) >= 120, 60)
    spin_for(executor, 0.2)
    # The run ended, and its last (short) batch went out with it.
    assert len(fine) == -(-120 // batch) and not node.engine.running
    assert len(fine_values(fine)) == 120
    ys, expect = offline(120)
    got_y = np.array([drv.y[k] for k in sorted(drv.y)])
    np.testing.assert_allclose(got_y, ys, rtol=0, atol=1e-12 * np.abs(
        ys).max())
    np.testing.assert_allclose(fine_values(fine), expect, rtol=0,
                               atol=1e-12 * np.abs(expect).max())
    stamps = [itf.stamp_ns(c.clock) for c in clock]
    assert stamps[:3] == [0, TS_NS, 2 * TS_NS]


def test_bad_commands_are_rejected_and_loop_goes_on(ros, executor):
    ctx, _ = ros
    node, probe = bring_up(ctx, executor, dict(PARAMS, samples=30))
    drv = Driver(probe)
    drv.bad = [itf.pack_command([np.nan, 0.0]),
               itf.pack_command([1.0, 2.0, 3.0]),
               itf.pack_command([1e300, 0.0])]        # beyond max_effort
    probe.create_subscription(JointState, 'joint_states', drv, 200)
    fine = probe.listen(JointTrajectory, 'output_fine')
    spin(executor, lambda: probe.matched('/effort_command', subscribers=1))
    start(executor, probe)
    spin(executor, lambda: len(fine) >= 30, 60)
    assert node.rejected == 90 and node.engine.missed_inputs == 0
    _, expect = offline(30)
    np.testing.assert_allclose(fine_values(fine), expect, rtol=0,
                               atol=1e-12 * np.abs(expect).max())


def test_missing_input_holds_last_after_timeout(ros, executor):
    """
    Samples 5 and 6 get no input: each is held after the wait limit.

    The limit (2 s) is far above a normal round trip, even on a loaded
    machine: only the two skipped samples may be given up on (with 0.2 s
    a slow answer could count as missed too).  Each is warned as awaited
    after input_timeout (0.5 s), then given up on, loudly.
    """
    ctx, _ = ros
    node, probe = bring_up(ctx, executor, dict(PARAMS, samples=12,
                                               input_timeout=0.5,
                                               lockstep_wait_limit=2.0))
    drv = Driver(probe, skip=(5, 6))
    probe.create_subscription(JointState, 'joint_states', drv, 200)
    fine = probe.listen(JointTrajectory, 'output_fine')
    spin(executor, lambda: probe.matched('/effort_command', subscribers=1))
    start(executor, probe)
    spin(executor, lambda: len(fine) >= 12, 60)
    assert node.engine.missed_inputs == 2
    status = node.diagnostic_status()
    values = {v.key: v.value for v in status.values}
    assert values['wait_failures.command'] == '2'
    assert status.message.startswith('run incomplete: 2 lockstep input(s)')
    # Offline: samples 5 and 6 hold u[4]; then the script goes on.
    sims = [pl.PlantSimulator(pl.ModalModel().scaled(mass=ms, frequency=fs),
                              5e-3, 20, x0=[p0, 0, 0, 0])
            for ms, fs, p0 in ((1.0, 1.0, 0.0), (1.2, 0.9, 0.3))]
    plants = pl.JointPlants(sims)
    expect, sent = [], 0
    u = np.zeros(2)
    for k in range(12):
        if k not in (5, 6):
            u = scripted(sent)
        sent += 1
        expect.append(plants.step(u).T.copy())
    np.testing.assert_allclose(fine_values(fine), np.array(expect), rtol=0,
                               atol=1e-12)


def test_lockstep_waits_for_a_late_command_and_equals_offline(ros,
                                                              executor):
    """
    u[5] comes 1.5 s late (input_timeout 0.3 s): waited for, not replaced.

    Lockstep: no wall-clock timeout may change a value.  The wait is
    warned and shown on /diagnostics (``lockstep_waiting.command`` = 5 and
    its seconds); nothing is missed, and the run equals the offline model
    as if u[5] had come at once.
    """
    ctx, _ = ros
    node, probe = bring_up(ctx, executor, dict(PARAMS, samples=12,
                                               input_timeout=0.3))
    drv = Driver(probe, skip=(5,))
    probe.create_subscription(JointState, 'joint_states', drv, 200)
    fine = probe.listen(JointTrajectory, 'output_fine')
    spin(executor, lambda: probe.matched('/effort_command', subscribers=1))
    start(executor, probe)
    spin(executor, lambda: 5 in drv.y, 60)
    spin_for(executor, 1.5)
    values = {v.key: v.value for v in node.diagnostic_status().values}
    assert values['lockstep_waiting.command'] == '5'
    assert float(values['lockstep_waiting_s.command']) >= 1.0
    assert len(fine) == 5 and node.engine.k == 5
    drv.pub.publish(itf.pack_command(scripted(5)))
    spin(executor, lambda: len(fine) >= 12, 60)
    assert node.engine.missed_inputs == 0
    values = {v.key: v.value for v in node.diagnostic_status().values}
    assert values['lockstep_waiting.command'] == '-1'
    assert values['wait_failures.command'] == '0'
    _, expect = offline(12)
    np.testing.assert_array_equal(fine_values(fine), expect)


def test_reset_and_restart(ros, executor):
    ctx, _ = ros
    node, probe = bring_up(ctx, executor, dict(PARAMS, samples=10))
    drv = Driver(probe)
    probe.create_subscription(JointState, 'joint_states', drv, 200)
    fine = probe.listen(JointTrajectory, 'output_fine')
    spin(executor, lambda: probe.matched('/effort_command', subscribers=1))
    start(executor, probe)
    spin(executor, lambda: len(fine) >= 10)
    first = fine_values(fine)
    drv.y.clear()
    start(executor, probe, '/plant_simulator_node/reset')
    start(executor, probe)
    spin(executor, lambda: len(fine) >= 20)
    second = fine_values(fine[10:])
    np.testing.assert_array_equal(first, second)   # same state, same input
    k, _ = itf.unpack_fine(fine[10], JOINTS, TS_NS, H_NS)
    assert k == 10                                  # time never goes back


def test_subprocess_matches_offline(ros, executor, sub_env, tmp_path):
    ctx, _ = ros
    pfile = bringup.write_params_file(tmp_path / 'plant.yaml',
                                      'plant_simulator_node',
                                      dict(PARAMS, samples=50,
                                           autostart=True))
    proc = subprocess.Popen(
        [bringup.executable('plant_simulator_node'), '--ros-args',
         '--params-file', str(pfile), '-r', 'effort_command:=/stage/u'],
        env=sub_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        probe = Probe(ctx)
        executor.add_node(probe)
        fine = probe.listen(JointTrajectory, 'output_fine')
        drv = Driver(probe, topic='/stage/u')
        probe.create_subscription(JointState, 'joint_states', drv, 200)
        spin(executor, lambda: len(fine) >= 50, 60)
        _, expect = offline(50)
        np.testing.assert_allclose(fine_values(fine), expect, rtol=0,
                                   atol=1e-12 * np.abs(expect).max())
    finally:
        assert stop_process(proc) == 0


@pytest.mark.parametrize('bad,reason', [
    (dict(**{'model.m': 0.0}), 'm must be finite and > 0'),
    (dict(**{'model.k': [0.5]}), 'k must be -1 or +1'),
    (dict(mass_scale=[1.0]), 'mass_scale must have one entry per joint'),
    (dict(mode='warp'), 'mode must be'),
])
def test_bad_parameters_exit_nonzero(bad, reason, sub_env, tmp_path):
    proc = plant_exit(dict(PARAMS, **bad), sub_env, tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert reason in proc.stderr


@pytest.mark.parametrize('arg', ['model.m:=-1.0', 'ts:=0.0',
                                 'substeps:=0', 'input_timeout:=-1.0',
                                 'thread_priority:=100',
                                 'thread_priority:=-2'])
def test_out_of_range_parameters_exit_2_without_traceback(arg, sub_env):
    """A value outside its declared range: exit 2, the reason, no trace."""
    proc = subprocess.run([bringup.executable('plant_simulator_node'),
                           '--ros-args', '-p', arg], env=sub_env,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert arg.split(':=')[0] in proc.stderr
    assert 'Traceback' not in proc.stderr


def test_realtime_mode_holds_inputs_from_arrival(ros, executor):
    """Real time, on arrival: inputs held from then, propagated exactly."""
    ctx, _ = ros
    node, probe = bring_up(ctx, executor, dict(joints=JOINTS,
                                               mode='realtime',
                                               actuation='on_arrival'))
    fine = probe.listen(Float64MultiArray, 'output_fine')     # the default
    ys = probe.listen(JointState, 'joint_states')
    pub = probe.publisher(Float64MultiArray, 'effort_command')
    spin(executor, lambda: probe.matched('/effort_command', subscribers=1))
    spin(executor, lambda: len(ys) >= 3)
    for u in ([0.02, -0.01], [0.0, 0.03], [-0.01, 0.0]):
        pub.publish(itf.pack_command(u))
        n = len(fine_values(fine))
        spin(executor, lambda n=n: len(fine_values(fine)) >= n + 4)
    pub.publish(itf.pack_command([np.nan, 0.0]))       # rejected
    spin(executor, lambda: node.rejected == 1)
    # Enough measurements whatever the load (a loaded machine skips ticks,
    # and then a period's fine grid comes with fewer y[k]).
    n = len(ys)
    spin(executor, lambda: len(ys) >= n + 12)
    assert len(node.engine.input_events) == 3
    # Replay offline from the recorded arrival instants.
    sims = [pl.PlantSimulator(pl.ModalModel(), 5e-3, 20) for _ in JOINTS]
    t, u = node.engine.plant.t0_ns, np.zeros(2)
    events = list(node.engine.input_events) + [(None, None)]
    expect = {}
    for te, ue in events:
        end = te if te is not None else node.engine.plant.t_ns
        g = -(-t // H_NS) * H_NS
        while g < end:
            expect[g] = [s.output_after((g - t) * 1e-9, ui)
                         for s, ui in zip(sims, u)]
            g += H_NS
        for s, ui in zip(sims, u):
            s.propagate((end - t) * 1e-9, ui)
        t = end
        if te is not None:
            u = ue
    # The node reaches each instant through its own chain of exact steps
    # (every tick, every arrival), the replay through another: they agree
    # to rounding, a few ulps of |y| per step of the longer chain.
    steps = (node.engine.plant.t_ns - node.engine.plant.t0_ns) // H_NS + 1
    scale = max(np.abs(v).max() for v in expect.values())
    tol = 4 * np.finfo(float).eps * scale * np.sqrt(steps)
    checked = 0
    for m in fine:
        k, vals = itf.unpack_fine(m, JOINTS, TS_NS, H_NS)
        for i in range(len(vals)):
            g = k * TS_NS + i * H_NS
            if g in expect:
                np.testing.assert_allclose(vals[i], expect[g], rtol=0,
                                           atol=tol)
                checked += 1
    assert checked >= 200
    assert any(np.abs(v).max() > 0 for v in expect.values())
    # y[k] is the true output at k Ts exactly (no noise configured).
    seen = 0
    for m in ys:
        k, y = itf.unpack_joint_values(m, JOINTS, TS_NS)
        if k * TS_NS in expect:
            np.testing.assert_allclose(y, expect[k * TS_NS], rtol=0,
                                       atol=tol)
            seen += 1
    assert seen >= 10


def test_realtime_refuses_lockstep_only_options(sub_env, tmp_path):
    pfile = bringup.write_params_file(
        tmp_path / 'p.yaml', 'plant_simulator_node',
        dict(joints=JOINTS, mode='realtime', **{'options.coulomb': 0.1}))
    proc = subprocess.run([bringup.executable('plant_simulator_node'),
                           '--ros-args', '--params-file', str(pfile)],
                          env=sub_env, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2
    assert 'lockstep options' in proc.stderr


def test_realtime_synchronous_actuation_on_sim_time(ros, executor):
    """u[k] acts on exactly [k Ts + D, ...): the lockstep plant's output."""
    ctx, _ = ros
    delay_ns = 2_000_000
    node, probe = bring_up(ctx, executor, dict(
        joints=JOINTS, mode='realtime', actuation_delay=delay_ns * 1e-9,
        use_sim_time=True, fine_batch=1))
    fine = probe.listen(Float64MultiArray, 'output_fine')
    ys = probe.listen(JointState, 'joint_states')
    pub = probe.publisher(Float64MultiArray, 'effort_command')
    clock = probe.publisher(Clock, '/clock')
    spin(executor, lambda: probe.matched('/effort_command', subscribers=1)
         and probe.matched('/clock', subscribers=1))
    k0, count = 100, 12
    u = np.random.default_rng(4).uniform(-0.02, 0.02, (count, 2))

    def at(t_ns, until):
        clock.publish(Clock(clock=itf.to_time(t_ns)))
        spin(executor, until)
    for i in range(count):
        k = k0 + i
        at(k * TS_NS, lambda k=k: any(
            itf.unpack_joint_values(m, JOINTS, TS_NS)[0] == k for m in ys))
        # The command arrives 1 ms after its sample, 1 ms before its instant.
        at(k * TS_NS + 1_000_000, lambda k=k: node.get_clock().now()
           .nanoseconds == k * TS_NS + 1_000_000)
        pub.publish(itf.pack_command(u[i]))
        spin(executor, lambda i=i: len(node.engine.input_events) == i + 1)
    at((k0 + count) * TS_NS + delay_ns, lambda: any(
        itf.unpack_fine(m, JOINTS, TS_NS, H_NS)[0] == k0 + count - 1
        for m in fine))
    c = node.engine.plant.counters
    assert (c.commands_on_time, c.commands_late) == (count, 0)
    assert c.min_slack_ns == delay_ns - 1_000_000
    got = {}
    for m in fine:
        k, vals = itf.unpack_fine(m, JOINTS, TS_NS, H_NS)
        got[k] = vals
    sims = pl.joint_plants(pl.ModalModel(), 2, 5e-3, 20,
                           actuation_delay=delay_ns * 1e-9)
    for i in range(count):
        want = sims.step(u[i]).T
        np.testing.assert_allclose(got[k0 + i], want, rtol=0,
                                   atol=1e-12 * np.abs(want).max() + 1e-18)


def test_a_delay_that_destabilises_the_loop_stops_the_plant(sub_env):
    proc = subprocess.run([bringup.executable('plant_simulator_node'),
                           '--ros-args', '-p', 'actuation_delay:=0.012'],
                          env=sub_env, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert 'unstable' in proc.stderr and 'largest stable' in proc.stderr
    assert 'Traceback' not in proc.stderr
