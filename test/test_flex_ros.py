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
Task flexibility through the ROS loop, over real DDS.

mr's theta, learned by ILC over ROS on the paper's move, is run unchanged
through the ROS loop on the family's moves that are not tiny; each run
equals the offline loop with the same theta (1e-9), and is within 1.5x of
the move's own optimum (ILC converged on it; its offline figure, which
the ROS loop reproduces as the transferred run shows).  ``make flex``
runs the whole table (own optima through ROS too, every method, PTC).
"""

from ff_snap_ros.apps import flex
from ff_snap_ros.core import experiment
from ff_snap_ros.core import ilc
from ff_snap_ros.core import transfer
import numpy as np
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_mr_theta_transfers_within_1_5x_over_ros(domain_id, tmp_path):
    setup = experiment.paper_setup()
    family = [(n, m) for n, m in transfer.move_family(setup)
              if not n.startswith('tiny')]
    assert len(family) >= 8
    assert any(m.n_joints == 2 for _, m in family)
    res = flex.transfer_over_ros(setup, family, 'mr', trials=2,
                                 out=str(tmp_path), own_over_ros=False,
                                 domain_id=domain_id, progress=None)
    want, _ = ilc.converged(setup, (1, 2, 4), 'mr')
    np.testing.assert_allclose(res['theta'], want[0], rtol=1e-6)
    for row in res['rows']:
        assert row['ros_vs_offline'] <= 1e-9, row
        assert row['transferred'] <= 1.5 * row['own'], row
