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
``ros2 run ff_snap_ros loop``: live lines, then Ctrl-C writes the run.

The console script as a subprocess: the five nodes start as processes in
real time, a live line comes each second, SIGINT stops everything with
exit code 0, and the logger's bag and JSON are there; the bag is on the
wall clock's sample instants (each message logged at its stamp).
"""

import json
import os
import re
import signal
import subprocess
import threading
import time

from ff_snap_ros import bringup
from mcap.reader import make_reader
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

pytestmark = [pytest.mark.ros, pytest.mark.slow]

LIVE = re.compile(r'^t=\s*\d+ s \| e\(t\) RMS ([-0-9.e+]+|-)[ ,].*\| '
                  r'missed \d+ \| cpu % plant \d+, trajectory \d+')


def test_loop_prints_live_lines_and_stops_cleanly_on_sigint(
        sub_env, tmp_path):
    out = tmp_path / 'runs'
    # A session of its own: if the test fails, its node processes go too.
    proc = subprocess.Popen([bringup.executable('loop'), '--out', str(out)],
                            env=sub_env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    lines, live = [], []

    def read():
        for line in proc.stdout:
            lines.append(line.rstrip('\n'))
    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    t_start = time.time_ns()
    try:
        end = time.monotonic() + 240
        while len(live) < 3 and proc.poll() is None and \
                time.monotonic() < end:
            time.sleep(0.2)
            live = [li for li in lines if LIVE.match(li)]
        assert len(live) >= 3, '\n'.join(lines)
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        reader.join(10)
    t_stop = time.time_ns()
    text = '\n'.join(lines)
    assert code == 0, text
    assert 'Traceback' not in text and 'MISMATCH' not in text
    # The move runs: the error has come (a number, not '-') by now.
    assert LIVE.match(live[-1]).group(1) != '-', text
    assert lines[-1].startswith('stopped (Ctrl-C): '), text
    bag, summary = out / 'mr', out / 'mr.json'
    assert (bag / 'metadata.yaml').exists() and summary.exists(), text
    assert str(bag) in lines[-1] and str(summary) in lines[-1]
    s = json.loads(summary.read_text())
    assert s['samples'] > 100 and s['recording']['dropped'] == 0
    # Real time: each message is logged at its stamp, on the wall clock.
    with open(bag / 'mr_0.mcap', 'rb') as f:
        stamps = [(m.log_time, deserialize_message(m.data, JointState))
                  for _, ch, m in make_reader(f).iter_messages(
                      topics=['/joint_states'], log_time_order=False)]
    assert len(stamps) > 100
    for log_time, msg in stamps:
        assert log_time == msg.header.stamp.sec * 10 ** 9 + \
            msg.header.stamp.nanosec
        assert t_start <= log_time <= t_stop
    for name in ('plant_simulator_node', 'logger_node'):
        assert os.path.exists(out / 'loop_logs' / (name + '.log'))
    # One experiment run in the output folder; what the logger recorded
    # while the processes started is apart, as runs named start-up*.
    listing = set(os.listdir(out))
    assert {'loop_logs', 'mr', 'mr.json', 'mr.png'} <= listing
    assert all(n.startswith('start-up') for n in listing
               - {'loop_logs', 'mr', 'mr.json', 'mr.png'}), listing
