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
The cost of OpenBLAS's worker threads on the loop's tiny matrices.

Times, in a fresh process per thread count, a 6x6 ``expm`` (what PTC's
zero dynamics need at a sample with a snap switch inside) and one
``PtcStream`` push per sample over the paper's move, with
``OPENBLAS_NUM_THREADS`` = 1 and = the machine's cores.  The nodes keep
OpenBLAS to one thread (``ff_snap_ros/nodes/__init__.py``).

    python bench/bench_blas_threads.py [--json [PATH]]
"""

import argparse
import json
import os
import subprocess
import sys

sys.path.insert(0, os.path.dirname(__file__))
from common import json_option, machine, report  # noqa: E402

CHILD = r'''
import json, time
import numpy as np
from scipy.linalg import expm
from ff_snap_ros.core import experiment, loop, ptc
a = np.random.default_rng(0).random((6, 6)) * 10
t = time.perf_counter()
for i in range(200):
    expm(a * (1 + i * 1e-3))
expm_us = (time.perf_counter() - t) / 200 * 1e6
s = experiment.paper_setup()
x = loop.reference_samples(s.reference, s.ts, s.samples + 8, 2.5e-3)
st = ptc.PtcStream(s.nominal, s.ts, 1)
t = time.perf_counter()
for k in range(x.shape[1]):
    st.push(x[:, k])
push_us = (time.perf_counter() - t) / x.shape[1] * 1e6
print(json.dumps(dict(expm_us=expm_us, ptc_push_us=push_us)))
'''


def measure(threads):
    """Return the timings of a fresh process with this many BLAS threads."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS=str(threads))
    out = subprocess.run([sys.executable, '-c', CHILD], env=env, check=True,
                         capture_output=True, text=True, timeout=600)
    return dict(threads=threads, **json.loads(out.stdout))


def main(argv=None):
    """Measure with one thread and with one per core; print or record."""
    p = argparse.ArgumentParser(prog='bench_blas_threads')
    json_option(p, 'blas-threads')
    args = p.parse_args(argv)
    rows = [measure(n) for n in (1, os.cpu_count() or 2)]
    report(args.json, {'machine': machine(), 'results': rows},
           lambda res: print(res['machine'] + '\n' + '\n'.join(
               'OPENBLAS_NUM_THREADS=%d: expm 6x6 %.1f us, PtcStream push '
               '%.1f us per sample' % (r['threads'], r['expm_us'],
                                       r['ptc_push_us'])
               for r in res['results'])))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
