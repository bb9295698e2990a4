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
The plant interface: a model that is not modal plugs in unchanged.

A three-mass chain in physical coordinates, given as (A, B, C), runs
through the simulator, the physical theta of the feedforward, the offline
loop and the ROS nodes, none of which knows its type.
"""

import dataclasses

from ff_snap_ros.apps import demo
from ff_snap_ros.core import experiment, loop
from ff_snap_ros.core import plant as pl
import numpy as np
import pytest
from scipy.linalg import eigh

TS = 5e-3
MASSES = np.array([2e-4, 1e-4, 1e-4])       # 4e-4 in all, as the paper
SPRINGS = np.array([40.0, 25.0])            # N/m between 1-2 and 2-3
DAMPING = 2e-4                               # N s/m per spring


def chain_matrices():
    """Mass, stiffness and damping matrices of the chain."""
    n = MASSES.size
    k = np.zeros((n, n))
    for i, ks in enumerate(SPRINGS):
        k[i:i + 2, i:i + 2] += ks * np.array([[1.0, -1.0], [-1.0, 1.0]])
    c = k / SPRINGS.mean() * DAMPING
    return np.diag(MASSES), k, c


def chain(output=2):
    """Actuator on mass 1, position of mass ``output + 1`` measured."""
    m, k, c = chain_matrices()
    n = MASSES.size
    minv = np.linalg.inv(m)
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-minv @ k, -minv @ c]])
    b = np.concatenate([np.zeros(n), minv[:, 0]])
    cc = np.zeros(2 * n)
    cc[output] = 1.0
    return pl.StateSpaceModel(a=tuple(a.reshape(-1)), b=tuple(b),
                              c=tuple(cc))


def test_modal_model_as_state_space_gives_the_same_everything():
    modal = pl.ModalModel(m=1e-3, k=(-1.0, 1.0), zeta=(0.01, 0.03),
                          omega=(300.0, 900.0))
    a, b, c = modal.state_space()
    ss = pl.StateSpaceModel(a=tuple(a.reshape(-1)), b=tuple(b), c=tuple(c))
    assert ss.mass == pytest.approx(modal.m, rel=1e-12)
    th_ss = ss.physical_theta((2, 4))
    th_modal = modal.physical_theta((2, 4))
    np.testing.assert_allclose(th_ss, th_modal, rtol=1e-9)
    w = np.array([1.0, 100.0, 300.0, 2000.0])
    np.testing.assert_allclose(ss.frequency_response(w),
                               modal.frequency_response(w), rtol=1e-12)
    np.testing.assert_allclose(ss.rest_state(0.3), modal.rest_state(0.3),
                               atol=1e-15)
    u = np.sin(np.arange(50) * 0.3)
    s1, s2 = pl.PlantSimulator(modal, TS), pl.PlantSimulator(ss, TS)
    for uk in u:
        np.testing.assert_allclose(s1.step(uk), s2.step(uk), rtol=1e-12,
                                   atol=1e-15)


def test_chain_physical_theta_against_its_modes():
    """c2 = total mass; c4 = -m^2 sum r_i / w_i^2 from the eigenmodes."""
    model = chain()
    m, k, _ = chain_matrices()
    w2, phi = eigh(k, m)                 # mass-normalised modes
    flex = w2 > 1e-9 * w2.max()
    residues = phi[2, flex] * phi[0, flex]     # output mass 3, input mass 1
    total = MASSES.sum()
    d_expect = -total ** 2 * np.sum(residues / w2[flex])
    theta = model.physical_theta((2, 4))
    assert theta[0] == pytest.approx(total, rel=1e-9)
    # The damping enters c4 only at second order (zeta^2): 1e-5 relative.
    assert theta[1] == pytest.approx(d_expect, rel=1e-4)
    np.testing.assert_allclose(model.rest_state(0.1),
                               [0.1, 0.1, 0.1, 0, 0, 0], rtol=1e-13,
                               atol=1e-13)


def test_chain_scaling_is_a_time_scaling():
    model = chain()
    scaled = model.scaled(mass=1.5, frequency=0.8)
    assert scaled.mass == pytest.approx(1.5 * model.mass, rel=1e-12)
    w = np.array([10.0, 200.0, 700.0])
    np.testing.assert_allclose(
        scaled.frequency_response(w),
        model.frequency_response(w / 0.8) / (0.8 ** 2 * 1.5), rtol=1e-10)


def test_chain_refuses_a_plant_without_rigid_body():
    with pytest.raises(ValueError, match='rigid-body'):
        pl.StateSpaceModel(a=(-1.0, 0.0, 0.0, -2.0), b=(1.0, 1.0),
                           c=(1.0, 0.0))


def chain_setup():
    return experiment.paper_setup(plant=chain())


def test_chain_through_the_offline_loop():
    """With the chain's physical theta mr beats bd and feedback only."""
    setup = chain_setup()
    rms = {m: loop.run_method(setup, m).summary()['all']['rms']
           for m in ('feedback', 'bd', 'mr')}
    assert rms['mr'] < rms['bd'] / 5 < rms['feedback'] / 5


@pytest.mark.ros
def test_chain_through_the_ros_nodes_equals_offline(domain_id, tmp_path):
    """The plant node builds the chain from model.type = state_space."""
    setup = chain_setup()
    ros, offline, _, _ = demo.compare(setup, ['mr'], out=str(tmp_path),
                                      domain_id=domain_id, progress=False)
    worst = demo.max_relative_difference(ros['mr'], offline['mr'])
    assert worst <= 1e-9, worst


def test_setup_variants_keep_every_field():
    setup = chain_setup()
    other = dataclasses.replace(setup, ts=2e-3, samples=10)
    assert other.plant == setup.plant and other.ts == 2e-3
