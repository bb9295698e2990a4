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
The closed loop over ROS, launch-free, against the offline pipeline.

Over real DDS, in one process and as one process per node (resolved as
``ros2 run`` does, each with a ``--params-file``), with the effort command
remapped to ros2_control's ``/effort_controller/commands`` and two joints
that each have their own theta and their own (mismatched) plant.
"""

from ff_snap_ros.apps import demo
from ff_snap_ros.core import experiment
from ff_snap_ros.core import loop
from ff_snap_ros.core import methods
import numpy as np
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

REMAPS = {'effort_command': '/effort_controller/commands'}


def two_joints():
    setup = experiment.paper_setup(n_joints=2, scale=(1.0, -1.5),
                                   mass_scale=(1.0, 1.1))
    theta = np.array([[0.0, 4e-4, 3.4e-9], [0.0, 4.4e-4, 3.9e-9]])
    return setup, theta


def check(ros, offline, ratio_min):
    for method in ros:
        worst = demo.max_relative_difference(ros[method], offline[method])
        assert worst <= 1e-9, (method, worst)
    ratio = ros['bd']['all']['rms'] / ros['mr']['all']['rms']
    assert ratio >= ratio_min, ratio
    for j in range(len(ros['mr']['joints'])):
        assert ros['mr']['joints'][j]['rms'] < ros['bd']['joints'][j]['rms']
    return ratio


def test_paper_setup_in_process(domain_id, tmp_path):
    """
    Check the README's figure: mr beats bd by about 104x in RMS e(t).

    Every method, PTC included (feedforward_node inverting the nominal
    model from the reference samples), equals the offline loop to 1e-9.
    """
    setup = experiment.paper_setup()
    ros, offline, recs, _ = demo.compare(setup, methods.NAMES, out=str(
        tmp_path), domain_id=domain_id, progress=False)
    ratio = check(ros, offline, 100.0)
    assert ratio == pytest.approx(104.4, rel=0.01)
    order = [ros[m]['all']['rms'] for m in
             ('feedback', 'sampled', 'bd', 'sampled_half', 'mr')]
    assert order == sorted(order, reverse=True)
    assert recs['mr']['e_fine'].shape == (1, setup.samples * 20)
    assert 'ptc' in ros
    assert ros['ptc']['all']['rms'] == pytest.approx(
        ros['mr']['all']['rms'], rel=0.1)


def test_two_joints_own_theta_remapped_in_process(domain_id, tmp_path):
    setup, theta = two_joints()
    ros, offline, _, _ = demo.compare(setup, ('bd', 'mr', 'ptc'),
                                      out=str(tmp_path), domain_id=domain_id,
                                      progress=False, theta=theta,
                                      remaps=REMAPS)
    check(ros, offline, 10.0)


def test_two_joints_as_processes(domain_id, tmp_path):
    setup, theta = two_joints()
    ros, offline, _, _ = demo.compare(setup, ('bd', 'mr', 'sampled_half'),
                                      processes=True, out=str(tmp_path),
                                      domain_id=domain_id, progress=False,
                                      theta=theta, remaps=REMAPS)
    check(ros, offline, 10.0)


def test_every_method_with_an_actuation_delay_in_process(domain_id,
                                                         tmp_path):
    """
    D = 2.5 ms, compensated: the ROS loop equals the offline loop.

    The plant applies u[k] at k Ts + D, trajectory_node publishes the
    reference on that grid for the feedforward (the half-sample baseline's
    second trajectory node too) and every method stays at its D = 0 level.
    """
    setup = experiment.paper_setup(actuation_delay=2.5e-3)
    ros, offline, _, _ = demo.compare(
        setup, ('bd', 'mr', 'sampled_half', 'ptc'), out=str(tmp_path),
        domain_id=domain_id, progress=False)
    check(ros, offline, 100.0)
    undelayed = experiment.paper_setup()
    for method in ('mr', 'ptc'):
        base = loop.run_method(undelayed, method).summary()['all']['rms']
        assert ros[method]['all']['rms'] <= 1.1 * base, method
