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
Shared fixtures of the ROS tests: isolated contexts, domains, executables.

Every ROS test runs on its own ROS_DOMAIN_ID (a per-session base plus a
counter) and discovery is kept on this machine
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``), so parallel runs and other
ROS graphs on the host never meet.
"""

import fcntl
import gc
import itertools
import os
import tempfile

import pytest

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.pop('ROS_LOCALHOST_ONLY', None)

BLOCK = 46           # domain ids per test session (reused after 46 tests)
BLOCKS = 5           # 1 ... 230: five concurrent sessions; Fast DDS accepts up to 232


def _claim_block():
    """
    Claim a block of domain ids for this session, exclusive on the host.

    A lock file per block, held (flock) for the life of the session, keeps
    two concurrent test runs on one machine off each other's domains.
    """
    start = os.getpid() % BLOCKS
    for i in range(BLOCKS):
        block = (start + i) % BLOCKS
        path = os.path.join(tempfile.gettempdir(),
                            'ff_snap_ros-test-domains-%d.lock' % block)
        f = open(path, 'w')
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        return f, 1 + block * BLOCK
    raise RuntimeError('all %d blocks of test domain ids are in use'
                       % BLOCKS)


_LOCK, _BASE = _claim_block()
_COUNTER = itertools.count()


def next_domain():
    """Return a domain id for one test, from this session's block."""
    return _BASE + next(_COUNTER) % BLOCK


@pytest.fixture
def domain_id():
    """Return a ROS_DOMAIN_ID private to this test."""
    return next_domain()


@pytest.fixture(scope='module')
def module_domain_id():
    """Return a ROS_DOMAIN_ID private to one test module's shared graph."""
    return next_domain()


@pytest.fixture
def ros(domain_id):
    """Yield an initialised rclpy Context on a private domain, and its id."""
    import rclpy
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    try:
        yield ctx, domain_id
    finally:
        rclpy.try_shutdown(context=ctx)
        gc.collect()            # frees what is left of it, its participant


@pytest.fixture
def executor(ros):
    """Return an EventsExecutor bound to the test's context."""
    from ff_snap_ros.nodes.common import make_executor
    ex = make_executor('events', ros[0])
    yield ex
    # Destroy the test's nodes with it.  A node left to the garbage
    # collector keeps its DDS writers alive after the context is shut down,
    # and a transient-local writer hands its history to every new reader:
    # a later test on a reused domain id got an earlier test's joints.
    nodes = ex.get_nodes()
    ex.shutdown()
    for node in nodes:
        node.destroy_node()     # a no-op when the test already did


@pytest.fixture
def sub_env(domain_id):
    """Return the environment for node subprocesses of this test."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    return env


def pytest_collection_modifyitems(session, config, items):
    """
    Run the linters first, before any test has started DDS.

    flake8 checks files in a process pool made by fork; forking a process
    in which Fast DDS threads are running can deadlock the children (seen:
    the suite hung in flake8 after the node tests).  Before the first ROS
    test there are no such threads.
    """
    items.sort(key=lambda item: 0 if item.get_closest_marker('linter')
               else 1)
