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


"""The parameter tables: complete, described, ranged, documented."""

import math
import os
import sys

from ff_snap_ros import bringup
from ff_snap_ros.nodes.parameters import Param, ParameterTable
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.parametrize('exe', sorted(bringup.NODES))
def test_every_parameter_is_described_and_ranged(exe):
    table = bringup.NODES[exe].node_class().PARAMETERS
    defaults = table.defaults()
    for p in table:
        assert p.description.strip(), p.name
        desc = p.descriptor()
        assert desc.description == p.description
        if p.numeric:
            assert p.low is not None and p.high is not None, p.name
            assert p.low <= p.high
            assert p.in_range(defaults[p.name]), (p.name, defaults[p.name])
            if not p.array:
                assert desc.floating_point_range or desc.integer_range
        # No default is empty or unset.
        value = defaults[p.name]
        assert value is not None
        assert not (p.array and len(value) == 0), p.name


def test_docs_are_generated_from_the_tables():
    sys.path.insert(0, os.path.join(REPO, 'tools'))
    import generate
    with open(os.path.join(REPO, 'docs', 'parameters.md')) as f:
        assert f.read() == generate.parameters_md(), \
            'docs/parameters.md is stale: run python3 tools/generate.py'


def test_param_rows_refuse_what_ros_cannot_hold():
    with pytest.raises(ValueError, match='range'):
        Param('x', 1.0, 'no range')
    with pytest.raises(ValueError, match='empty list'):
        Param('x', [], 'untyped empty list')
    with pytest.raises(ValueError, match='twice'):
        ParameterTable(Param('x', True, 'a'), Param('x', False, 'b'))


def test_coercion_and_ranges():
    p = Param('x', 1.0, 'x', low=0.0, high=2.0)
    assert p.coerce(1) == 1.0 and type(p.coerce(1)) is float
    with pytest.raises(TypeError):
        p.coerce(True)
    with pytest.raises(TypeError):
        p.coerce('1.0')
    assert not p.in_range(math.nan) and not p.in_range(3.0)
    table = ParameterTable(p, Param('n', [1, 2], 'n', low=0, high=5))
    assert table.check({'x': 2, 'n': (3, 4)}) == {'x': 2.0, 'n': [3, 4]}
    with pytest.raises(ValueError, match='must lie in'):
        table.check({'n': [9]})
    text = table.yaml({'x': 0.5})
    assert text.startswith('/**:\n  ros__parameters:\n')
    assert '    x: 0.5\n' in text


def test_paper_params_files_are_current():
    sys.path.insert(0, os.path.join(REPO, 'tools'))
    import generate
    for rel, text in generate.files().items():
        with open(os.path.join(REPO, rel)) as f:
            assert f.read() == text(), \
                '%s is stale: run tools/generate.py' % rel


def _check_paper_file(ctx, file_of, remaps, fqn):
    """Start every node of the paper loop from its file, check its values."""
    from ff_snap_ros.core import experiment
    setup = experiment.paper_setup()
    for cfg in bringup.node_configs(setup, 'mr'):
        args = ['--ros-args', '--params-file', file_of(cfg)]
        for r in remaps:
            args += ['-r', r]
        node = cfg.kind.node_class()(context=ctx, cli_args=args)
        try:
            assert node.get_fully_qualified_name() == fqn(cfg)
            for name, value in cfg.params.items():
                if (cfg.exe, name) == ('plant_simulator_node', 'autostart'):
                    value = True           # the file's one difference
                assert node.params[name] == value, (cfg.name, name)
        finally:
            node.destroy_node()


@pytest.mark.ros
def test_paper_node_files_reach_renamed_nodes_in_a_namespace(
        ros, tmp_path, monkeypatch):
    """config/paper/<node>.yaml (/**) reaches -r __node:=x -r __ns:=/y."""
    monkeypatch.chdir(tmp_path)       # the logger's default output_dir
    _check_paper_file(
        ros[0], lambda c: os.path.join(REPO, 'config', 'paper',
                                       c.exe + '.yaml'),
        ['__node:=renamed', '__ns:=/robot1'], lambda c: '/robot1/renamed')


@pytest.mark.ros
def test_paper_params_file_loads_into_every_node_in_a_namespace(
        ros, tmp_path, monkeypatch):
    """Each node reads its /**/<name> section, even in a namespace."""
    monkeypatch.chdir(tmp_path)       # the logger's default output_dir
    path = os.path.join(REPO, 'config', 'paper_lockstep.yaml')
    _check_paper_file(ros[0], lambda c: path, ['__ns:=/robot1'],
                      lambda c: '/robot1/' + c.name)


def _get_all(executor, probe, name):
    """Do what ``ros2 param dump`` does: list, then get every parameter."""
    from rclpy.parameter import parameter_value_to_python
    from rclpy.parameter_client import AsyncParameterClient
    from rosutil import spin
    client = AsyncParameterClient(probe, name)
    spin(executor, client.services_are_ready)
    fut = client.list_parameters()
    spin(executor, fut.done)
    names = list(fut.result().result.names)
    fut = client.get_parameters(names)
    spin(executor, fut.done)
    values = fut.result().values
    assert len(values) == len(names), 'a parameter is not set'
    return {n: parameter_value_to_python(v) for n, v in zip(names, values)}


@pytest.mark.ros
@pytest.mark.parametrize('exe', sorted(bringup.NODES))
def test_get_and_dump_every_parameter_and_load_it_back(ros, executor, exe,
                                                       tmp_path,
                                                       monkeypatch):
    """Every declared parameter has a value; a dump loads back the same."""
    monkeypatch.chdir(tmp_path)       # the logger's default output_dir
    from rosutil import Probe
    ctx, _ = ros
    cls = bringup.NODES[exe].node_class()
    node = cls(context=ctx, cli_args=['--ros-args', '-r',
                                      '__node:=renamed'])
    probe = Probe(ctx)
    executor.add_node(node)
    executor.add_node(probe)
    try:
        got = _get_all(executor, probe, 'renamed')
        for p in cls.PARAMETERS:
            assert p.name in got, p.name
            assert got[p.name] is not None, p.name
        ours = {k: v for k, v in got.items() if k in cls.PARAMETERS.rows}
        dump = tmp_path / 'dump.yaml'
        dump.write_text(cls.PARAMETERS.yaml(ours))     # under /**
    finally:
        executor.remove_node(node)
        node.destroy_node()
    fresh = cls(context=ctx, cli_args=['--ros-args', '--params-file',
                                       str(dump), '-r', '__ns:=/other'])
    executor.add_node(fresh)
    try:
        again = _get_all(executor, probe, '/other/' + cls.NAME)
        for name, value in ours.items():
            assert again[name] == value, name
    finally:
        executor.remove_node(fresh)
        fresh.destroy_node()
