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

"""Tests of the feedback design and the sampled-data margins."""

import numpy as np
import pytest
from scipy import signal

from ff_snap_ros.core import control as ct
from ff_snap_ros.core import plant as pl

TS = 5e-3


def test_default_design_is_stable_with_sensible_margins():
    b, a = ct.design(ct.ControllerDesign(), TS)
    mg = ct.margins(pl.ModalModel(), b, a, TS)
    assert mg.stable
    assert mg.gain_margin_db >= 6.0
    assert mg.phase_margin >= 30.0
    assert mg.modulus_margin >= 0.5
    assert 7.5 <= mg.crossover <= 8.5


def test_margins_detect_instability():
    b, a = ct.design(ct.ControllerDesign(bandwidth=10.0, notch=54.0), TS)
    assert not ct.margins(pl.ModalModel(), b, a, TS).stable
    # Raising the gain by more than the gain margin destabilises.
    b, a = ct.design(ct.ControllerDesign(), TS)
    mg = ct.margins(pl.ModalModel(), b, a, TS)
    assert ct.margins(pl.ModalModel(), b * mg.gain_margin * 1.05, a,
                      TS).stable is False
    assert ct.margins(pl.ModalModel(), b * mg.gain_margin * 0.95, a,
                      TS).stable


def test_controller_stream_matches_lfilter():
    b, a = ct.design(ct.ControllerDesign(notch=54.0), TS)
    rng = np.random.default_rng(0)
    e = rng.normal(size=(2, 200))
    k = ct.Controller(b, a, n_joints=2)
    got = np.stack([k.step(e[:, i]).copy() for i in range(200)], axis=1)
    np.testing.assert_allclose(got, signal.lfilter(b, a, e, axis=1),
                               rtol=1e-12, atol=1e-12)


def test_crossover_gain():
    spec = ct.ControllerDesign(bandwidth=5.0, mass=1e-3)
    num, den = spec.continuous()
    s = 2j * np.pi * 5.0
    assert abs(np.polyval(num, s) / np.polyval(den, s) / (1e-3 * s * s)) \
        == pytest.approx(1.0, rel=1e-12)


@pytest.mark.parametrize('kwargs', [dict(bandwidth=0.0), dict(mass=-1.0),
                                    dict(alpha=0.5), dict(notch=-1.0),
                                    dict(bandwidth=float('nan'))])
def test_bad_design(kwargs):
    with pytest.raises(ValueError):
        ct.ControllerDesign(**kwargs)


def test_bandwidth_above_nyquist():
    with pytest.raises(ValueError, match='Nyquist'):
        ct.design(ct.ControllerDesign(bandwidth=150.0), TS)
