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

"""Tests of the e(t) summaries."""

from ff_snap_ros.core import metrics
import numpy as np


def test_on_sample_and_intersample_split():
    t = np.arange(40) * 0.25e-3
    e = np.zeros((1, 40))
    e[0, ::20] = 2.0                  # on-sample points only
    s = metrics.summarize(t, e, 20)
    row = s['joints'][0]
    assert row['rms_on_sample'] == 2.0 and row['rms_intersample'] == 0.0
    assert row['max'] == 2.0 and s['all']['rms'] == np.sqrt(8 / 40)


def test_one_point_per_period_has_no_intersample():
    t = np.arange(10) * 5e-3
    s = metrics.summarize(t, np.ones((1, 10)), 1)
    assert s['joints'][0]['rms_on_sample'] == 1.0
    assert np.isnan(s['joints'][0]['rms_intersample'])
    assert np.isnan(s['joints'][0]['max_intersample'])


def test_phase_labels():
    v = np.array([[0.0, 1.0, 1.0, 1.0, 0.0, 1e-20]])
    a = np.array([[0.0, 2.0, 0.0, 1e-15, 0.0, 0.0]])
    np.testing.assert_array_equal(metrics.classify_phases(v, a),
                                  [[2, 0, 1, 1, 2, 2]])
    e = np.arange(6.0)[None]
    s = metrics.summarize(np.arange(6.0), e, 1,
                          metrics.classify_phases(v, a))
    assert s['joints'][0]['rms_acceleration'] == 1.0
    assert s['joints'][0]['rms_constant_velocity'] == np.sqrt((4 + 9) / 2)
