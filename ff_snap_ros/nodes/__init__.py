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
The ROS 2 nodes: thin glue from parameters and topics to the core.

Importing this package (every node's process does, before numpy is
loaded) keeps OpenBLAS to one thread unless ``OPENBLAS_NUM_THREADS`` is
set: the loop's numerics are tiny matrices, for which BLAS worker threads
only cost.  On a loaded 2-core machine a 6x6 ``expm`` (PTC's zero
dynamics over a fraction of a sample) took 1.7-6.3 ms with OpenBLAS's own
threads and 34-80 us with one (``bench/bench_blas_threads.py``,
``bench/results/blas-threads.json``).

In a node's own process (its console script, as ``ros2 run`` starts it)
the import also holds SIGINT and SIGTERM (blocks them) until the node's
runner takes them (:func:`.common.run`): a stop signal that comes while
the modules load is then served by the runner as an orderly stop.
Python's own handler would raise KeyboardInterrupt wherever the import
is, and one raised in a callback whose exceptions Python ignores (seen:
importlib's module-lock callback) was lost, and the node ran on for
good.
"""

import os
import signal
import sys

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

#: The nodes' console scripts.
NODE_SCRIPTS = ('trajectory_node', 'feedforward_node', 'feedback_node',
                'plant_simulator_node', 'logger_node')


def _node_script():
    """Return whether this process is a node's console script."""
    main = sys.modules.get('__main__')
    argv = getattr(sys, 'argv', None) or ['']
    return os.path.basename(argv[0]) in NODE_SCRIPTS and \
        str(getattr(main, '__requires__', '')).startswith('ff-snap-ros')


if _node_script():
    signal.pthread_sigmask(signal.SIG_BLOCK, (signal.SIGINT, signal.SIGTERM))
