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
