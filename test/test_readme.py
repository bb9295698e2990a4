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


"""The examples of README.md and docs/goals.md run as written."""

import os
import re
import shlex
import subprocess
import time

from ff_snap_ros.core import paper
import numpy as np
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.ros
def test_scripted_bringup_example_runs(domain_id, tmp_path, monkeypatch):
    text = open(os.path.join(REPO, 'README.md')).read()
    section = text[text.index('## Scripted bringup'):]
    code = re.search(r'```python\n(.*?)```', section, re.S).group(1)
    assert 'domain_id=42' in code
    code = code.replace('domain_id=42', 'domain_id=%d' % domain_id)
    monkeypatch.chdir(tmp_path)
    exec(compile(code, 'README.md', 'exec'), {})
    assert os.path.exists(tmp_path / 'runs' / 'mr.json')


@pytest.mark.ros
def test_runtime_goal_example_runs(domain_id, monkeypatch):
    """The goal example, against trajectory_node started as docs/goals.md says."""
    import shlex
    import subprocess

    from ff_snap_ros import bringup
    section = open(os.path.join(REPO, 'docs', 'goals.md')).read()
    shell = re.search(r'```bash\n(.*?)```', section, re.S).group(1).strip()
    args = shlex.split(shell)
    assert args[:3] == ['ros2', 'run', 'ff_snap_ros']
    code = re.search(r'```python\n(.*?)```', section, re.S).group(1)
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain_id))
    proc = subprocess.Popen([bringup.executable(args[3])] + args[4:],
                            env=dict(os.environ), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT)
    import signal

    def too_long(*_):
        raise TimeoutError('the docs/goals.md example did not finish')
    old = signal.signal(signal.SIGALRM, too_long)
    signal.alarm(60)                  # the example's loops have no timeout
    try:
        exec(compile(code, 'docs/goals.md', 'exec'), {})
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
        proc.send_signal(subprocess.signal.SIGINT)
        out = proc.communicate(timeout=20)[0].decode()
    assert proc.returncode == 0, out
    assert 'accepted' in out


def _commands(section):
    """Return the ``ros2 run ff_snap_ros`` lines of a section's bash block."""
    block = re.search(r'```bash\n(.*?)```', section, re.S).group(1)
    lines = block.replace('\\\n', ' ').splitlines()
    return [shlex.split(line)[3:] for line in lines
            if line.startswith('ros2 run ff_snap_ros ')]


@pytest.mark.ros
@pytest.mark.slow
def test_jtc_example_runs(ros, executor, sub_env, tmp_path):
    """The JTC example's commands, as written: messages on the JTC topic."""
    from ament_index_python.packages import get_package_prefix
    from ff_snap_ros.wire import layouts as itf
    from ff_snap_ros.nodes.feedforward_node import JTC_QOS
    from rosutil import Probe, spin, stop_process
    from trajectory_msgs.msg import JointTrajectory
    text = open(os.path.join(REPO, 'README.md')).read()
    start = text.index('### JointTrajectoryController (effort)')
    section = text[start:text.index('\n## ', start)]
    cmds = _commands(section)
    assert [c[0] for c in cmds] == ['trajectory_node', 'feedforward_node']
    assert 'joint_trajectory:=/joint_trajectory_controller/joint_trajectory' \
        in cmds[1]
    probe = Probe(ros[0])
    executor.add_node(probe)
    got = []
    probe.create_subscription(
        JointTrajectory, '/joint_trajectory_controller/joint_trajectory',
        lambda m: got.append((time.time_ns(), m)), JTC_QOS)
    lib = os.path.join(get_package_prefix('ff_snap_ros'), 'lib',
                       'ff_snap_ros')
    procs = []
    try:
        for cmd in cmds:
            log = open(tmp_path / (cmd[0] + '.log'), 'w')
            procs.append(subprocess.Popen(
                [os.path.join(lib, cmd[0])] + cmd[1:], env=sub_env,
                stdout=log, stderr=subprocess.STDOUT))
        spin(executor, lambda: len(got) >= 40, timeout=60.0)
    finally:
        codes = [stop_process(p) for p in procs]
    assert codes == [0, 0]
    ts_ns, offset = 5_000_000, 1_000_000
    ahead = []
    for t_rx, msg in got:
        stamp, times, pos, vel, acc, eff = itf.unpack_controller_trajectory(
            msg, ['joint1', 'joint2'])
        p = len(times) // 2
        assert 1 <= p <= 16 and len(times) == 2 * p
        np.testing.assert_array_equal(times[0::2], np.arange(p) * ts_ns)
        np.testing.assert_array_equal(times[1::2],
                                      np.arange(1, p + 1) * ts_ns - 1000)
        np.testing.assert_array_equal(eff[0::2], eff[1::2])
        assert (stamp - offset) % ts_ns == 0
        assert stamp <= t_rx                      # starts in the past
        ahead.append(stamp + int(times[-1]) - t_rx)
    # Ends ahead of its arrival: the newest sample at most 7 + 7 ahead
    # (mr's frame completes one sample after it; preview 8, and blocks of
    # 8 samples: up to 7 more), less the latency.
    # How many arrive before they end is latency, not structure: a loaded
    # clean-clone CI run once had 9 of 40 held up to 222 ms.  So only one
    # is required to, which no window could without its preview.
    assert max(ahead) <= (8 + paper.BLOCK - 1) * ts_ns + offset
    assert max(ahead) > 0, sorted(ahead)
