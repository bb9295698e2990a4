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


"""The README's scripted-bringup example runs as written."""

import os
import re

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
    """The goal example, against trajectory_node started as the README says."""
    import shlex
    import subprocess

    from ff_snap_ros import bringup
    text = open(os.path.join(REPO, 'README.md')).read()
    section = text[text.index('## Commanding motion at runtime'):]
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
        raise TimeoutError('the README goal example did not finish')
    old = signal.signal(signal.SIGALRM, too_long)
    signal.alarm(60)                  # the example's loops have no timeout
    try:
        exec(compile(code, 'README.md', 'exec'), {})
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
        proc.send_signal(subprocess.signal.SIGINT)
        out = proc.communicate(timeout=20)[0].decode()
    assert proc.returncode == 0, out
    assert 'accepted' in out
