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
"""

import os

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
