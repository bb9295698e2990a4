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
bringup.node_configs: every Setup field reaches the objects a node builds.

A Setup with every field away from its default is turned into node
configurations; each node is constructed from them (real rclpy, no
traffic needed) and the objects it builds -- reference, plants, K, theta
-- are compared with the ones the offline loop builds from the Setup.
"""

import dataclasses

from ff_snap_ros import bringup
from ff_snap_ros.core import control as ct
from ff_snap_ros.core import experiment
from ff_snap_ros.core import plant as pl
from ff_snap_ros.core import ptc
from ff_snap_ros.core.errors import ConfigurationError
import numpy as np
import pytest
from rclpy.parameter import Parameter


def every_field():
    """Return a Setup with every field set away from its default."""
    values = dict(
        joints=('x1', 'x2'),
        move=dict(moves=(0.02, -0.03), v=0.4, a=15.0, j=1500.0, d=3e5,
                  dwell=0.2, start_delay=0.03, repeat=2, quantize=True),
        scale=(1.0, -0.5), start=(0.1, -0.2),
        plant=pl.ModalModel(m=4.2e-4, k=(0.5,), zeta=(0.02,),
                            omega=(300.0,), viscous=1e-4,
                            allow_any_gain=True),
        mass_scale=(1.1, 0.9), frequency_scale=(0.95, 1.05),
        nominal=pl.ModalModel(m=3.9e-4, k=(-1.0,), zeta=(0.02,),
                              omega=(320.0,)),
        controller=ct.ControllerDesign(bandwidth=7.0, mass=3.9e-4,
                                       lowpass=200.0, notch=54.0),
        options=pl.PlantOptions(saturation=2.0, quantization=1e-7,
                                noise_std=1e-8, seed=5),
        ts=4e-3, substeps=16, samples=123, actuation_delay=1.5e-3,
        compensated_delay=1.25e-3)
    names = {f.name for f in dataclasses.fields(experiment.Setup)}
    assert set(values) == names, 'a new Setup field needs a case here'
    return experiment.Setup(**values)


def build(ctx, cfg):
    cls = cfg.kind.node_class()
    return cls(context=ctx, cli_args=['--ros-args', '-r',
                                      '__node:=%s' % cfg.name],
               parameter_overrides=[Parameter(k, value=v)
                                    for k, v in cfg.params.items()])


@pytest.mark.ros
def test_every_setup_field_reaches_the_nodes(ros, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)       # the logger's default output_dir
    ctx, _ = ros
    setup = every_field()
    cfgs = {c.name: c for c in bringup.node_configs(setup, 'mr')}
    nodes = {name: build(ctx, c) for name, c in cfgs.items()}
    try:
        for node in nodes.values():
            assert node.joints == list(setup.joints)
            assert node.ts == setup.ts
        t = np.linspace(-0.01, setup.reference.duration + 0.05, 2001)
        for name in ('trajectory_node',):
            np.testing.assert_array_equal(
                nodes[name].reference.evaluate(t),
                setup.reference.evaluate(t))
        plant = nodes['plant_simulator_node']
        want = setup.make_plants()
        assert plant.substeps == setup.substeps
        assert plant.engine.samples == setup.samples
        assert nodes['trajectory_node'].actuation_delay == 1.25e-3
        for got, exp in zip(plant.plants.sims, want.sims):
            assert got.actuation.delay_ns == exp.actuation.delay_ns == \
                1_500_000
            assert got.model == exp.model
            assert got.options == exp.options
            np.testing.assert_array_equal(got.x, exp.x)
        assert nodes['feedback_node'].spec == setup.controller
        np.testing.assert_array_equal(nodes['feedforward_node'].theta,
                                      setup.theta())
        logger = nodes['logger_node']
        assert (logger.samples, logger.substeps) == (setup.samples,
                                                     setup.substeps)
    finally:
        for node in nodes.values():
            node.destroy_node()


@pytest.mark.ros
def test_ptc_feedforward_node_gets_the_nominal_model(ros):
    """Method 'ptc': feedforward_node inverts the Setup's nominal model."""
    ctx, _ = ros
    setup = every_field()
    cfgs = {c.name: c for c in bringup.node_configs(setup, 'ptc')}
    assert cfgs['feedforward_node'].params['inversion'] == 'ptc'
    assert cfgs['feedback_node'].params['use_feedforward']
    node = build(ctx, cfgs['feedforward_node'])
    try:
        want = ptc.ptc_design(setup.nominal, setup.ts)
        got = node.ff.stream.design
        assert node.inversion == 'ptc' and node.ff.preview == want.n
        np.testing.assert_array_equal(got.b_lift_inv, want.b_lift_inv)
        np.testing.assert_array_equal(got.t_normal, want.t_normal)
    finally:
        node.destroy_node()


def test_configs_are_checked_against_the_node_tables():
    with pytest.raises(ConfigurationError, match='unknown parameter'):
        bringup.NodeConfig('plant_simulator_node', 'p', {'model.mass': 1.0})
    with pytest.raises(TypeError, match='double'):
        bringup.NodeConfig('plant_simulator_node', 'p', {'ts': 'fast'})
    with pytest.raises(ConfigurationError, match='must lie in'):
        bringup.NodeConfig('plant_simulator_node', 'p', {'ts': -1.0})


def test_injection_and_half_sample_configs():
    setup = experiment.paper_setup()
    names = [c.name for c in bringup.node_configs(setup, 'sampled_half')]
    assert 'trajectory_ff' in names
    cfgs = {c.name: c for c in bringup.node_configs(setup, 'sampled_half')}
    assert cfgs['trajectory_ff'].params['time_shift'] == setup.ts / 2
    cfgs = {c.name: c for c in bringup.node_configs(setup, 'mr',
                                                    injection=True)}
    assert cfgs['trajectory_node'].params['moves'] == [0.0]
    assert cfgs['trajectory_ff'].params['moves'] == list(
        setup.move['moves'])
    with pytest.raises(ConfigurationError, match='injection'):
        bringup.node_configs(setup, 'feedback', injection=True)


def test_expected_graph_from_the_node_endpoints():
    setup = experiment.paper_setup()
    b = bringup.Bringup(bringup.node_configs(setup, 'mr'),
                        remaps={'effort_command': '/cmd'})
    graph = b._expected_graph()
    assert graph['/joint_states'] == (1, 4)   # feedback, traj, logger, us
    assert graph['/cmd'] == (1, 1)
    assert graph['/reference'] == (1, 1)               # feedback
    assert graph['/actuation_reference'] == (1, 1)    # feedforward
    assert graph['/feedforward_block'] == (1, 2)        # feedback, logger
    assert graph['/effort_command_block'] == (1, 1)     # logger
    assert '/feedforward_stamped' not in graph      # stamped_output is off
    assert '/effort_command' not in graph
    assert '/joint_trajectory' not in graph          # jtc_output is off
    cfgs = [bringup.NodeConfig(c.exe, c.name, dict(c.params, jtc_output=True),
                               {'joint_trajectory': '/jtc/joint_trajectory'})
            if c.exe == 'feedforward_node' else c
            for c in bringup.node_configs(setup, 'mr')]
    graph = bringup.Bringup(cfgs)._expected_graph()
    assert graph['/jtc/joint_trajectory'] == (1, 0)   # a writer, no reader


def test_process_prefix_and_environment_per_node(monkeypatch, tmp_path):
    """A node's process gets its command prefix and its variables."""
    started = {}

    class FakePopen:
        def __init__(self, cmd, env, **kw):
            name = next(a.split(':=')[1] for a in cmd
                        if a.startswith('__node:='))
            started[name] = (cmd, env)

    monkeypatch.setattr(bringup.subprocess, 'Popen', FakePopen)
    monkeypatch.setenv('FF_TEST_GONE', 'here')
    cfgs = bringup.node_configs(experiment.paper_setup(), 'mr',
                                output_dir=str(tmp_path))
    b = bringup.Bringup(
        cfgs, processes=True, domain_id=7, workdir=str(tmp_path),
        prefix={'plant_simulator_node': ['ip', 'netns', 'exec', 'robot']},
        env={'plant_simulator_node': {'FF_TEST_SET': 1,
                                      'FF_TEST_GONE': None}})
    b._start_processes()
    for _, log in b.procs.values():
        log.close()
    cmd, env = started['plant_simulator_node']
    assert cmd[:4] == ['ip', 'netns', 'exec', 'robot']
    assert cmd[4] == bringup.executable('plant_simulator_node')
    assert env['FF_TEST_SET'] == '1' and 'FF_TEST_GONE' not in env
    assert env['ROS_DOMAIN_ID'] == '7'
    cmd, env = started['feedback_node']
    assert cmd[0] == bringup.executable('feedback_node')
    assert env['FF_TEST_GONE'] == 'here' and 'FF_TEST_SET' not in env


def test_process_prefix_for_unknown_nodes_or_in_process_is_refused():
    cfgs = bringup.node_configs(experiment.paper_setup(), 'mr')
    with pytest.raises(ConfigurationError, match='does not start'):
        bringup.Bringup(cfgs, processes=True, prefix={'robot': ['x']})
    with pytest.raises(ConfigurationError, match='processes=True'):
        bringup.Bringup(cfgs, prefix={'plant_simulator_node': ['x']})
    with pytest.raises(ConfigurationError, match='does not start'):
        bringup.Bringup(cfgs, processes=True, env={'nobody': {'A': 1}})


def test_an_actuation_delay_the_loop_cannot_hold_is_refused():
    setup = experiment.paper_setup(actuation_delay=10e-3)
    with pytest.raises(ConfigurationError, match='unstable.*largest stable'):
        bringup.node_configs(setup, 'mr')
    with pytest.raises(ConfigurationError, match='actuation_delay > 0'):
        bringup.node_configs(experiment.paper_setup(), 'mr', realtime=True)
    cfgs = bringup.node_configs(experiment.paper_setup(), 'mr',
                                realtime=True, actuation='on_arrival')
    plant = next(c for c in cfgs if c.exe == 'plant_simulator_node')
    assert plant.params['actuation'] == 'on_arrival'
