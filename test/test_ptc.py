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
PTC (perfect tracking control): state exactness on the nominal plant.

The lifted inversion of the ZOH plant puts the nominal plant on the
desired state at every frame instant; the desired state is the one whose
output is r(t) (its zero dynamics checked against an independent ODE
solution); on a rigid body PTC is exactly m xi_mr^2 (eq. 31 is PTC of the
integrator).
"""

import math

from ff_snap_ros.core import differentiators as dif
from ff_snap_ros.core import experiment
from ff_snap_ros.core import loop
from ff_snap_ros.core import methods
from ff_snap_ros.core import ptc
from ff_snap_ros.core import transfer
from ff_snap_ros.core.errors import ConfigurationError
from ff_snap_ros.core.plant import ModalModel, PlantSimulator
import numpy as np
import pytest
from scipy.linalg import expm


def _short(samples=80, **move):
    return experiment.paper_setup(samples=samples, move=dict(
        dict(moves=(0.05,)), **move))


@pytest.mark.parametrize('quantize', [False, True])
def test_state_exact_at_frame_instants_on_the_nominal_plant(quantize):
    s = _short(quantize=quantize)
    x = loop.reference_samples(s.reference, s.ts, s.samples)
    u, states = ptc.ptc_feedforward(s.nominal, s.ts, x)
    n = ptc.ptc_design(s.nominal, s.ts).n
    assert n == 4 and u.shape == (1, s.samples)
    sim = PlantSimulator(s.nominal, s.ts, s.substeps)
    scale = np.abs(states[0]).max(axis=0)
    worst = 0.0
    for k in range(s.samples):
        if k % n == 0:
            xd = states[0, k // n]
            worst = max(worst, float(np.max(np.abs(sim.x - xd) / scale)))
            assert sim.y == pytest.approx(x[0, k, 0], abs=1e-15)
        sim.step(u[0, k])
    assert worst < 1e-12, worst


def _exact_q(setup, frames):
    """Mode q at the frame instants, solved piece by piece (expm)."""
    z, w = setup.nominal.zeta[0], setup.nominal.omega[0]
    seq = setup.reference.sequences[0]
    cuts = np.union1d(seq.breakpoints, frames)
    cuts = cuts[(cuts >= 0) & (cuts <= frames[-1])]
    aug = np.zeros((6, 6))
    aug[0, 0] = -w / (2 * z)
    aug[0, 3] = -1.0 / (2 * z * w)          # forcing: -r'' / (2 zeta w)
    aug[1:, 1:] = np.eye(5, k=1)            # the reference's polynomial
    q, t, got = 0.0, 0.0, []
    for t_next in cuts[1:]:
        if len(got) < frames.size and abs(t - frames[len(got)]) < 1e-12:
            got.append(q)
        st = np.concatenate([[q], seq.evaluate(np.array([t]))[0]])
        q = float((expm(aug * (t_next - t)) @ st)[0])
        t = t_next
    got.append(q)
    return np.array(got)


@pytest.mark.parametrize('move', [
    dict(moves=(0.05,)),                # switches on the sample grid
    dict(moves=(0.1,), v=0.2, samples=0),   # switches inside samples
])
def test_desired_state_follows_the_zero_dynamics(move):
    """
    Check the mode q of the paper's plant: 2 zeta w q' + w^2 q = -r''.

    Independently of the stream: the ODE solved exactly piece by piece
    between the reference's true snap switches.  With the reference the
    stream is exact; from samples alone too, because the switch inside a
    sample is reconstructed from the two samples around it (taking each
    sample as one quartic left 29 % of q's peak for the second move).
    """
    s = _short(**move)
    x = loop.reference_samples(s.reference, s.ts, s.samples)
    _, exact = ptc.ptc_feedforward(s.nominal, s.ts, x, s.reference)
    _, samples = ptc.ptc_feedforward(s.nominal, s.ts, x)
    want = _exact_q(s, np.arange(exact.shape[1]) * 4 * s.ts)
    peak = np.max(np.abs(want))
    assert peak > 1e-5
    np.testing.assert_allclose(exact[0, :, 2], want, rtol=0,
                               atol=1e-9 * peak)
    off = np.max(np.abs(samples[0, :, 2] - want)) / peak
    assert off < 1e-9, off


@pytest.mark.parametrize('name', ['tiny 5e-5 rad', 'a, j halved',
                                  'snap bound x4', 'two joints (1, -0.6)'])
def test_from_samples_alone_equals_along_the_reference(name):
    """
    Check what feedforward_node computes: PTC from the samples alone.

    On the moves of the flexibility family whose snap switches inside
    samples (one per sample, or several: a pulse shorter than Ts), u_ff
    equals PTC along the true reference to 1e-9 of its peak.
    """
    s = dict(transfer.move_family(experiment.paper_setup()))[name]
    x = loop.reference_samples(s.reference, s.ts, s.samples)
    exact, _ = ptc.ptc_feedforward(s.nominal, s.ts, x, s.reference)
    stream = ptc.PtcStream(s.nominal, s.ts, s.n_joints)
    got = np.zeros_like(exact)
    for k in range(s.samples):
        first, vals = stream.push(x[:, k])
        got[:, first:first + vals.shape[1]] = vals[:, :s.samples - first]
    done = stream.emitted
    assert stream.switches['one'] > 0
    np.testing.assert_allclose(got[:, :done], exact[:, :done], rtol=0,
                               atol=1e-9 * np.max(np.abs(exact)))


def test_on_a_rigid_body_ptc_is_m_times_xi_mr2():
    s = _short()
    body = ModalModel(k=(), zeta=(), omega=())
    x = loop.reference_samples(s.reference, s.ts, s.samples)
    u, _ = ptc.ptc_feedforward(body, s.ts, x)
    ref = body.m * dif.xi_mr(x, 2, s.ts)
    np.testing.assert_allclose(u, ref, rtol=1e-9,
                               atol=1e-12 * np.max(np.abs(ref)))


def test_stream_in_any_chunking_equals_batch():
    s = _short()
    x = loop.reference_samples(s.reference, s.ts, s.samples)
    u, _ = ptc.ptc_feedforward(s.nominal, s.ts, np.concatenate([x, -x]))
    stream = ptc.PtcStream(s.nominal, s.ts, 2)
    assert (stream.preview, stream.frame) == (4, 4)
    got = np.zeros((2, s.samples))
    for k in range(s.samples):
        first, vals = stream.push(np.stack([x[0, k], -x[0, k]]))
        got[:, first:first + vals.shape[1]] = vals[:, :s.samples - first]
    done = stream.emitted
    np.testing.assert_array_equal(got[:, :done], u[:, :done])


def test_non_minimum_phase_and_bad_samples_are_refused():
    two = ModalModel(k=(-1.0, -1.0), zeta=(0.01, 0.01),
                     omega=(2 * math.pi * 54, 2 * math.pi * 160))
    with pytest.raises(ConfigurationError, match='minimum-phase'):
        ptc.ptc_design(two, 5e-3)
    stream = ptc.PtcStream(ModalModel(), 5e-3)
    with pytest.raises(ConfigurationError, match='shape'):
        stream.push(np.zeros(4))
    with pytest.raises(ConfigurationError, match='non-finite'):
        stream.push([np.nan, 0, 0, 0, 0])


def test_method_row_and_closed_loop():
    """PTC is a method row; on the nominal plant it is as good as mr."""
    m = methods.method('ptc')
    assert 'ptc' in methods.NAMES and m.feedforward and not m.learnable
    with pytest.raises(ConfigurationError, match='not both'):
        methods.Method('x', 'x', 'mr', inversion='ptc')
    s = experiment.paper_setup()
    rms = {m: loop.run_method(s, m).summary()['all']['rms']
           for m in ('bd', 'mr', 'ptc')}
    assert rms['ptc'] < rms['bd'] / 50
    assert rms['ptc'] == pytest.approx(rms['mr'], rel=0.2)
