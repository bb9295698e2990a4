#!/usr/bin/env python3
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


"""Write docs/parameters.md from the nodes' parameter tables."""

import os
import sys

HEADER = """# Parameters

Generated from each node's parameter table (`PARAMETERS` in
`ff_snap_ros/nodes/<node>.py`) by `python3 tools/parameter_docs.py`;
`test/test_parameters.py` fails when this file is out of date.  Numbers
are SI unless the description says otherwise; every list default that
says "per joint" has one entry per name in `joints`.
"""


def text():
    """Return the Markdown of every node's table."""
    from ff_snap_ros import bringup
    parts = [HEADER]
    for exe, kind in bringup.NODES.items():
        parts.append('\n## %s\n\n' % exe)
        parts.append(kind.node_class().PARAMETERS.markdown())
    return ''.join(parts)


def main():
    """Write the file next to this script's repository."""
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    sys.path.insert(0, repo)
    path = os.path.join(repo, 'docs', 'parameters.md')
    with open(path, 'w') as f:
        f.write(text())
    print(path)


if __name__ == '__main__':
    main()
