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
Baselines: the jerk-limited reference, converged ILC, modes.

Short versions of ``bench/bench_baselines.py`` and ``bench/bench_modes.py``
(whose full tables are in docs/evidence.md): what they claim, checked.
The jerk-limited tests need ruckig (a test dependency) and skip without.
"""

import dataclasses
import math

from ff_snap_ros.core import baselines
from ff_snap_ros.core import experiment
from ff_snap_ros.core import ilc
from ff_snap_ros.core import loop
from ff_snap_ros.core import transfer
from ff_snap_ros.core.errors import ConfigurationError
from ff_snap_ros.core.plant import ModalModel, snap_coefficient
import numpy as np
import pytest

HZ = 2 * math.pi


def _jerk_limited(setup):
    pytest.importorskip('ruckig')
    mv = setup.move
    return baselines.jerk_limited(setup.reference,
                                  (mv['v'], mv['a'], mv['j']))


def test_jerk_limited_twin_same_moves_times_and_bounds():
    s = experiment.paper_setup()
    jl = _jerk_limited(s)
    seq, twin = s.reference.sequences[0], jl.sequences[0]
    assert twin.motion_end == pytest.approx(seq.motion_end, abs=1e-12)
    t = np.linspace(0.0, seq.duration, 40001)
    x = jl.evaluate(t)[0]
    for col, bound in zip((1, 2, 3), (s.move['v'], s.move['a'],
                                      s.move['j'])):
        assert np.max(np.abs(x[:, col])) <= bound * (1 + 1e-9)
    assert np.all(x[:, 4] == 0.0)
    # The same rest positions between moves; C^2 at every piece start.
    for t0, p0 in zip(seq.move_starts, seq.offsets):
        assert jl.evaluate(np.array([t0]))[0, 0, 0] == pytest.approx(p0)
    bp = twin.breakpoints
    left = jl.evaluate(bp - 1e-12)[0, :, :3]
    right = jl.evaluate(bp)[0, :, :3]
    np.testing.assert_allclose(left, right, atol=1e-8)
    np.testing.assert_allclose(x[-1], [seq.end, 0, 0, 0, 0], atol=1e-15)


def test_why_snap():
    """Snap-limited + mr acc/snap beats jerk-limited + acc (RMS, residual)."""
    s = experiment.paper_setup()
    jl = _jerk_limited(s)

    def fig(**kw):
        r = loop.run_method(s, 'mr', **kw)
        settle = r.e_fine[r.labels() == 2]
        return r.summary()['all']['rms'], np.sqrt(np.mean(settle ** 2))
    snap = fig()
    jerk = fig(orders=(1, 2), reference=jl)
    assert jerk[0] > 20 * snap[0]
    assert jerk[1] > 20 * snap[1]


def test_piece_reference_refuses_bad_tables():
    with pytest.raises(ConfigurationError, match='piece table'):
        baselines.PieceReference([0.0], np.zeros((2, 5)), 0.0, 1.0)
    with pytest.raises(ConfigurationError, match='increase'):
        baselines.PieceReference([1.0, 0.0], np.zeros((2, 5)), 0.0, 1.0)


def test_converged_ilc_relearns_theta_under_mismatch():
    """+20 % mass: physical theta is off, converged ILC finds 1.2 m."""
    s = dataclasses.replace(experiment.paper_setup(), mass_scale=(1.2,))
    th, g = ilc.converged(s, (1, 2, 4), 'mr')
    assert th[0, 1] == pytest.approx(1.2 * 4e-4, rel=0.01)
    phys = loop.run_method(s, 'mr').summary()['all']['rms']
    ilc_rms = loop.run_method(s, 'mr', theta=th).summary()['all']['rms']
    assert ilc_rms < phys / 50
    # The fixed point is the least-squares optimum of the true loop.
    e0 = ilc.trial_error(loop.run(s))
    e = ilc.trial_error(loop.run_method(s, 'mr', theta=th))
    np.testing.assert_allclose(g.T @ e, 0.0, atol=1e-9 * np.abs(
        g.T @ e0).max())


def test_several_modes_snap_basis_helps_and_bound_holds():
    model = ModalModel(k=(-1.0, 1.0), zeta=(0.01, 0.01),
                       omega=(HZ * 54, HZ * 140))
    s = experiment.paper_setup(plant=model)
    assert s.theta()[0, 2] == pytest.approx(
        -4e-4 * (-1 / (HZ * 54) ** 2 + 1 / (HZ * 140) ** 2))
    assert s.theta()[0, 2] == snap_coefficient(4e-4, model.k, model.omega)
    _, e = ilc.lower_bound(s)
    bound = np.sqrt(np.mean(e ** 2))
    rms = {}
    for orders in ((1, 2), (1, 2, 4)):
        th, _ = ilc.converged(s, orders, 'mr')
        rms[orders] = loop.run_method(s, 'mr', theta=th,
                                      orders=orders).summary()['all']['rms']
        assert rms[orders] >= bound
    assert rms[(1, 2, 4)] < rms[(1, 2)] / 5


def test_offline_transfer_hook():
    """Check that mr's theta from the paper's move holds on unseen ones."""
    s = experiment.paper_setup()
    family = dict(transfer.move_family(s))
    assert len(family) >= 8
    assert family['two joints (1, -0.6)'].n_joints == 2
    theta, rows = transfer.transfer(
        s, [(n, family[n]) for n in ('-0.1 rad', 'two joints (1, -0.6)')],
        'mr')
    assert theta[1] == pytest.approx(4e-4, rel=1e-3)
    for row in rows:
        assert row['lower_bound'] <= row['own'] <= row['transferred']
        assert row['transferred'] < 1.5 * row['own'], row
