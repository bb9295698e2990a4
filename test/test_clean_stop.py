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
A clean stop: SIGINT or SIGTERM to every node of a running loop.

The five nodes run as processes (``ros2 run`` resolution) in lockstep; in
the middle of the run every process gets the signal at once.  Each must
exit 0 with no traceback and no FATAL line, and the logger must have
written the run (bag, JSON).
"""

import json
import os
import signal
import time

from ff_snap_ros import bringup
from ff_snap_ros.core import experiment
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]


@pytest.mark.parametrize('executor', ['events', 'single'])
@pytest.mark.parametrize('sig', ['SIGINT', 'SIGTERM'])
def test_every_node_stops_cleanly_mid_run(domain_id, tmp_path, executor,
                                          sig):
    setup = experiment.paper_setup(move=dict(repeat=50))
    cfgs = bringup.node_configs(setup, 'mr', output_dir=str(tmp_path))
    b = bringup.Bringup(cfgs, processes=True, domain_id=domain_id,
                        executor=executor, workdir=str(tmp_path / 'w'))
    os.makedirs(b.workdir, exist_ok=True)
    with b:
        b.wait_for_graph(60)
        b.reset()
        start = b.watcher.periods
        b.call('/plant_simulator_node/start')
        assert b.spin_until(lambda: b.watcher.periods - start >= 100, 60)
        assert b.watcher.periods - start < setup.samples   # mid-run
        for proc, _ in b.procs.values():
            proc.send_signal(getattr(signal, sig))
        end = time.monotonic() + 30
        for name, (proc, _) in b.procs.items():
            proc.wait(timeout=max(1.0, end - time.monotonic()))
        codes = {name: proc.returncode
                 for name, (proc, _) in b.procs.items()}
        logs = {name: open(os.path.join(b.workdir, name + '.log'),
                           errors='replace').read()
                for name in b.procs}
    for name, code in codes.items():
        assert code == 0, (name, code, logs[name][-2000:])
        assert 'Traceback' not in logs[name], (name, logs[name][-3000:])
        assert 'FATAL' not in logs[name], (name, logs[name][-3000:])
        # The one-line summary of the node's deadlines and counters.
        assert 'samples,' in logs[name] and 'missed' in logs[name], name
    summary = json.loads((tmp_path / 'mr.json').read_text())
    assert summary['samples'] >= 50 and summary['recording']['dropped'] == 0
    assert (tmp_path / 'mr' / 'metadata.yaml').exists()
