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

"""Shared helpers of the benchmark scripts: timing, the machine, results."""

import datetime
import json
import os
import platform
import shlex
import statistics
import subprocess
import sys
import time

#: The folder of the recorded results, one file per benchmark and config.
RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'results')
#: Older results kept in a result file's ``history``, newest first.
HISTORY = 10


def _cpu():
    cpu = platform.processor() or platform.machine()
    try:
        with open('/proc/cpuinfo') as f:
            for line in f:
                if line.startswith('model name'):
                    return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return cpu


def machine():
    """Describe this machine and the date in one line, for the output."""
    return '%s, %d cores, Python %s, %s' % (
        _cpu(), os.cpu_count(), platform.python_version(),
        datetime.date.today().isoformat())


def machine_info():
    """Describe this machine as a record: platform, CPU, cores, kernel."""
    return dict(platform=platform.platform(), cpu=_cpu(),
                nproc=os.cpu_count(), kernel=platform.release(),
                python=platform.python_version())


def commit():
    """
    Return ``git rev-parse HEAD``, '-dirty' added if tracked files changed.

    None outside a git work tree.
    """
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        head = subprocess.run(['git', 'rev-parse', 'HEAD'], cwd=here,
                              check=True, capture_output=True,
                              text=True).stdout.strip()
        dirty = subprocess.run(
            ['git', 'status', '--porcelain', '--untracked-files=no'],
            cwd=here, check=True, capture_output=True, text=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    return head + ('-dirty' if dirty.strip() else '')


def result_path(name):
    """
    Return the recorded result file of ``name``: bench/results/NAME.json.

    Relative to the working directory when it is under it.
    """
    path = os.path.join(RESULTS, name + '.json')
    rel = os.path.relpath(path)
    return path if rel.startswith(os.pardir) else rel


def json_option(parser, name, default=None):
    """
    Add ``--json [PATH]``: write the result, by default to its file.

    ``--json -`` prints the stamped result on stdout instead.  ``name``
    None: ``--json`` alone gives '' and the script names the file from
    its options (``default`` says how, for the help).
    """
    const = result_path(name) if name else ''
    parser.add_argument(
        '--json', nargs='?', const=const, default=None, metavar='PATH',
        help='write the result with machine, date, commit and command '
        '(PATH default %s; - prints it)' % (default or const))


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


def report(path, payload, text, argv=None):
    """
    Print a benchmark's result as text (``text(payload)``) and record it.

    ``path`` is its ``--json``: None prints the text only, '-' the stamped
    result instead of the text, any other path prints the text and writes
    the result there (:func:`write_result`).
    """
    if path != '-':
        text(payload)
    if path:
        write_result(path, payload, argv)


def write_result(path, payload, argv=None):
    """
    Write a benchmark's result to ``path`` (its ``--json``), stamped.

    The file holds ``machine`` (:func:`machine_info`), ``date`` (UTC,
    ISO 8601), ``commit`` (:func:`commit`) and ``command`` (the command
    line: ``python`` and ``argv``, by default ``sys.argv``), then the
    payload (its own one-line ``machine``, if any, gives way to the
    record).  If the file exists, its previous result, without its own
    history, becomes the first entry of ``history``, which keeps the
    last :data:`HISTORY`.  ``path`` '-' prints the result instead.
    """
    argv = sys.argv if argv is None else argv
    result = dict(machine=machine_info(),
                  date=datetime.datetime.now(datetime.timezone.utc)
                  .isoformat(timespec='seconds'),
                  commit=commit(),
                  command=shlex.join(['python'] + list(argv)))
    result.update((k, v) for k, v in payload.items()
                  if k not in result and k != 'history')
    if path == '-':
        print(json.dumps(result, indent=1))
        return result
    history = []
    if os.path.exists(path):
        with open(path) as f:
            previous = json.load(f)
        history = [previous] + previous.pop('history', [])
    result['history'] = history[:HISTORY]
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = path + '.tmp'
    with open(tmp, 'w') as f:
        json.dump(result, f, indent=1)
        f.write('\n')
    os.replace(tmp, path)
    print('\nwrote', path)
    return result
