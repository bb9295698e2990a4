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

"""Shared helpers of the benchmark scripts: timing and the machine line."""

import datetime
import os
import platform
import statistics
import time


def machine():
    """Describe this machine and the date, for the recorded results."""
    cpu = platform.processor() or platform.machine()
    try:
        with open('/proc/cpuinfo') as f:
            for line in f:
                if line.startswith('model name'):
                    cpu = line.split(':', 1)[1].strip()
                    break
    except OSError:
        pass
    return '%s, %d cores, Python %s, %s' % (
        cpu, os.cpu_count(), platform.python_version(),
        datetime.date.today().isoformat())


def rss_mb(pid='self'):
    """Return the resident set size of a process [MB] (NaN if unknown)."""
    with open('/proc/%s/status' % pid) as f:
        for line in f:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    return float('nan')


def best_of(fn, repeat=5, number=1):
    """Median and min wall time of ``fn()`` over ``repeat`` runs [s]."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return statistics.median(times), min(times)


def md_table(head, rows):
    """Return a markdown table: a header and rows of strings or numbers."""
    def cell(v):
        return '%.3g' % v if isinstance(v, float) else str(v)
    lines = ['| ' + ' | '.join(head) + ' |',
             '|' + '---|' * len(head)]
    lines += ['| ' + ' | '.join(cell(v) for v in r) + ' |' for r in rows]
    return '\n'.join(lines)


def error_figures(result):
    """
    RMS and max of e(t) of one offline run, overall and per phase.

    Keys: ``rms``, ``max``, ``rms_on_sample``, ``rms_intersample``,
    ``rms_<phase>`` and ``max_<phase>`` for the phases of
    ``ff_snap_ros.core.metrics.PHASES`` (settling: after the moves, the
    residual vibration), all joints together.
    """
    import numpy as np
    from ff_snap_ros.core import metrics
    e = result.e_fine
    labels = result.labels()
    s = result.summary()['all']
    out = dict(s)
    for code, name in enumerate(metrics.PHASES):
        sel = e[labels == code]
        out['rms_' + name] = float(np.sqrt(np.mean(sel ** 2))) \
            if sel.size else float('nan')
        out['max_' + name] = float(np.max(np.abs(sel))) \
            if sel.size else float('nan')
    return out


def write_json(path, result):
    """Write a benchmark's result to ``path`` (its ``--json``), and say so."""
    import json
    with open(path, 'w') as f:
        json.dump(result, f, indent=1)
    print('\nwrote', path)
