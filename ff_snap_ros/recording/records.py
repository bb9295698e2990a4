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
Run records on disk: atomic NPZ data, JSON summary, PNG plots.

Schema of ``<name>.npz`` (one run; J joints, K samples, N fine points per
sample; all times relative to the run's first sample):

=================  ==========  ==============================================
key                shape       meaning
=================  ==========  ==============================================
``joints``         (J,)        joint names
``ts``             ()          control period [s]
``substeps``       ()          N
``first_index``    ()          absolute sample index of the run's sample 0
``k``              (K,)        sample index, relative
``t``              (K,)        ``k Ts`` [s]
``t_fine``         (K N,)      fine-grid times [s]
``r_fine``         (J, K N)    exact reference r(t)
``v_fine``         (J, K N)    exact r'(t)
``a_fine``         (J, K N)    exact r''(t)
``y_fine``         (J, K N)    true plant output y(t)
``e_fine``         (J, K N)    e(t) = r(t) - y(t)
``phase``          (J, K N)    0 acceleration, 1 constant velocity, 2 settling
``y``              (J, K)      measured y[k] (nan where not received)
``u``              (J, K)      command u[k] (nan where not received)
``u_ff``           (J, K)      feedforward u_ff[k] (nan where not received)
=================  ==========  ==============================================

Every file is written to a temporary name in the same folder, flushed,
fsync'ed and renamed over the target, so a reader never sees half a file
and an interrupted write leaves the previous version intact.
"""

import json
import os
import tempfile

import numpy as np

__all__ = ['atomic_write', 'load_run', 'save_json', 'save_run']


def atomic_write(path, write):
    """Write ``path`` atomically: ``write(fileobj)`` fills a temp file."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix='.' + os.path.basename(
        path) + '.', suffix='.tmp')
    try:
        with os.fdopen(fd, 'wb') as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def save_run(path, **arrays):
    """Save a run's arrays to ``path`` (.npz) atomically."""
    return atomic_write(path, lambda f: np.savez(f, **arrays))


def load_run(path):
    """Load a run saved by :func:`save_run` as a dict of arrays."""
    with np.load(path, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def save_json(path, obj):
    """Write ``obj`` as indented JSON atomically."""
    text = json.dumps(obj, indent=2, sort_keys=True, default=float) + '\n'
    return atomic_write(path, lambda f: f.write(text.encode()))


def remove_run(folder, name):
    """
    Remove a run's files (bag folder, JSON, NPZ, PNG) from ``folder``.

    For tools that rerun a named run in the same folder (the demo, the
    tuner): logger_node never overwrites a run, it records ``<name>-1``.
    """
    import shutil
    shutil.rmtree(os.path.join(folder, name), ignore_errors=True)
    for ext in ('.json', '.npz', '.png'):
        path = os.path.join(folder, name + ext)
        if os.path.exists(path):
            os.remove(path)
