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
Two hosts on one machine: the plant alone across a (lossy) veth link.

Each test makes two network namespaces joined by a veth pair
(``tools/twohosts.py``), runs plant_simulator_node in the "robot" one and
the other nodes with the bringup in the "host" one, as processes, with
Fast DDS on UDPv4 only (no shared memory) and deletes both namespaces
afterwards, whatever happened.  Skipped, with the reason, where network
namespaces cannot be made (not root, or not allowed); the loss tests also
where nftables is missing and cannot be installed.
"""

import os
import re
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(
    os.path.abspath(__file__))), 'tools'))
import twohosts  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]
TIMEOUT = 120.0
_REASON = []


@pytest.fixture
def link():
    """Yield a fresh link; check both namespaces are gone afterwards."""
    if not _REASON:
        _REASON.append(twohosts.unsupported())
    if _REASON[0]:
        pytest.skip(_REASON[0])
    with twohosts.Link() as ln:
        yield ln
    assert not ln.exists(), ln.names()


@pytest.fixture
def lossy(link):
    """Return ``link`` once nft drops packets on it (else skip)."""
    reason = twohosts.ensure_nft()
    if reason:
        pytest.skip(reason)
    try:
        link.loss(50)
        link.loss(0)
    except twohosts.LinkError as exc:
        pytest.skip('nftables cannot drop packets here: %s' % exc)
    return link


def run(link, path, domain_id, **kw):
    """Run across the link; print what a reader of the test log wants."""
    r = twohosts.run_across(link, str(path), domain_id, timeout=TIMEOUT,
                            **kw)
    if not kw.get('realtime'):
        r['offline'] = twohosts.offline_difference(r)
    print('\n' + twohosts.describe(r))
    assert r['robot_ns_pids'] == [r['plant_pid']], 'robot: only the plant'
    assert all(rc == 0 for rc in r['returncodes'].values()), \
        r['returncodes']
    # No process of the loop maps a Fast DDS shared-memory segment.
    assert not any(r['shm'].values()), r['shm']
    return r


def assert_equal_to_single_host(r):
    off = r['offline']
    assert max(off['difference'].values()) <= 1e-9, off
    plant = r['diagnostics']['/plant_simulator_node']
    assert plant['missed_inputs'] == '0'
    # y(t) and e(t) are complete.  Under loss the measurement of one of
    # the last samples (or the command that waits for it) can still be on
    # its way when the logger has every period's fine grid and closes the
    # run: it arrives after the run, is counted in after_run and is NaN in
    # the record.  Nowhere else.
    assert not off['missing']['y_fine'] and not off['missing']['e_fine']
    late = [k for key in ('y', 'u', 'u_ff') for k in off['missing'][key]]
    assert all(k >= r['samples'] - 3 for k in late), off['missing']
    logger = r['summaries']['logger_node']
    assert int(re.search(r'after_run (\d+)', logger).group(1)) >= len(late)


def test_lockstep_across_the_link_equals_the_single_host_run(
        link, domain_id, tmp_path):
    r = run(link, tmp_path, domain_id, loss=0)
    assert_equal_to_single_host(r)
    # The traffic crossed the veth: at least a command in per sample and
    # a measurement out, and it carries the bytes.  The plant is the only
    # process on the robot side, so the robot's loopback (reported) cannot
    # carry anything between it and another node.
    veth = r['veth']['robot']
    samples = r['samples']
    assert veth['rx_packets'] >= samples and veth['tx_packets'] >= samples
    assert veth['rx_bytes'] >= 100 * samples, veth
    assert veth['tx_bytes'] >= 500 * samples, veth


def test_reliable_lockstep_over_5_and_20_percent_loss_equals_lossless(
        lossy, domain_id, tmp_path):
    for loss in (5, 20):
        r = run(lossy, tmp_path / str(loss), domain_id, loss=loss)
        assert r['dropped']['in'] > 0 and r['dropped']['out'] > 0
        assert_equal_to_single_host(r)


def test_realtime_over_20_percent_loss_counts_its_late_samples(
        lossy, domain_id, tmp_path):
    """
    Every period the plant had no fresh command is counted, whatever lost.

    A command whose packet was dropped arrives after its period at the
    earliest (the repair needs the writer's next heartbeat): so the
    plant's ``periods_without_input`` is at least about the measured loss
    into the robot times the periods (half of that is asserted: repairs
    within the period happen); lost measurements add to it.
    """
    r = run(lossy, tmp_path, domain_id, loss=20, realtime=6.0)
    assert r['dropped']['in'] > 0 and r['dropped']['out'] > 0
    plant = r['counted']['/plant_simulator_node']
    periods = plant['periods_completed']
    assert periods >= 0.8 * r['samples'], plant
    assert plant['periods_without_input'] > 0
    expected = r['loss_measured']['in'] * periods
    assert plant['periods_without_input'] >= 0.5 * expected, \
        (plant, expected)
    # An independent reader of y on the host side sees late measurements.
    assert r['watcher']['late'] > 0, r['watcher']
    # The plant's shutdown summary (the whole life of the node) says at
    # least as much as what it counted during the run.
    line = r['summaries']['plant_simulator_node']
    total = int(re.search(r'periods_without_input (\d+)', line).group(1))
    assert total >= plant['periods_without_input'], line
    for name, summary in r['summaries'].items():
        assert re.search(r'\d+ samples, \d+ missed', summary), (name,
                                                                summary)


def test_difference_separates_what_the_record_lacks():
    """A NaN of the record is reported missing (by sample), not a diff."""
    import numpy as np
    k = np.arange(4)
    ref = {'k': k, 'y': np.ones((1, 4)), 'u': np.ones((1, 4)),
           'u_ff': np.ones((1, 4)), 'y_fine': np.ones((1, 8)),
           'e_fine': np.ones((1, 8))}
    rec = {key: np.array(v, dtype=float) for key, v in ref.items()}
    rec['y'][0, 3] = np.nan
    rec['y_fine'][0, 2] = np.nan                   # sample 1 of 2 points
    rec['u'][0, 0] = 1.5
    diff, missing = twohosts.difference(rec, ref)
    assert missing == {'y': [3], 'u': [], 'u_ff': [], 'y_fine': [1],
                       'e_fine': []}
    assert diff == {'y': 0.0, 'u': 0.5, 'u_ff': 0.0, 'y_fine': 0.0,
                    'e_fine': 0.0}
