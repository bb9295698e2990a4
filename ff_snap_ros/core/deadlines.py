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
Deadline accounting: lateness per sample and misses, reported honestly.

A :class:`DeadlineMonitor` is fed one value per sample -- how late the
node acted on it (publish time minus the sample's deadline, or an input's
arrival minus the instant it was due) -- and a count of the samples it
missed altogether.  It keeps the last ``window`` latenesses in a fixed
ring (constant memory and O(1) per sample, whatever the run length) and
totals since the start, and classifies the recent past as OK, WARN or
ERROR.  The nodes publish its :meth:`DeadlineMonitor.report` on
``/diagnostics`` and print :meth:`DeadlineMonitor.summary` at shutdown.
"""

import math

import numpy as np

from .checks import integer, number

__all__ = ['DeadlineMonitor', 'ERROR', 'OK', 'WARN']

OK, WARN, ERROR = 0, 1, 2


class DeadlineMonitor:
    """
    Lateness and misses of a periodic task.

    Parameters
    ----------
    period : float
        The task's period [s] (for the thresholds' defaults).
    window : int
        Latenesses kept for the recent statistics (default 1000: 5 s at
        200 Hz).
    warn : float
        p99 lateness above which the level is WARN [s] (default period/5).
    error : float
        Lateness above which a sample counts as missed when it is
        recorded [s] (default: one period; inf: never, for a task with no
        deadline such as the lockstep round trip).

    """

    def __init__(self, period, window=1000, warn=None, error=None):
        self.period = number('period', period, positive=True)
        self.window = integer('window', window)
        self.warn = self.period / 5 if warn is None else number(
            'warn', warn, positive=True)
        self.error = self.period if error is None else float(error)
        if not self.error > 0:
            raise ValueError('error must be > 0 (inf: never), got %r'
                             % (error,))
        self._ring = np.zeros(self.window)
        self.reset()

    def reset(self):
        """Forget everything (a new run)."""
        self._n = 0                  # latenesses recorded in total
        self.samples = 0
        self.missed = 0
        self.over_warn = 0           # samples later than warn, in total
        self.max_lateness = 0.0
        self._missed_at_report = 0
        self.recent_missed = 0

    def record(self, lateness):
        """
        One sample served ``lateness`` seconds after its deadline.

        A lateness beyond ``error`` also counts the sample as missed (it
        was served, but too late to be of use in a loop at this period).
        Non-finite values are refused (a clock fault must not poison the
        statistics).
        """
        lateness = float(lateness)
        if not math.isfinite(lateness):
            raise ValueError('lateness must be finite, got %r' % lateness)
        self._ring[self._n % self.window] = lateness
        self._n += 1
        self.samples += 1
        if lateness > self.max_lateness:
            self.max_lateness = lateness
        if lateness > self.warn:
            self.over_warn += 1
        if lateness > self.error:
            self.missed += 1

    def miss(self, count=1):
        """Count ``count`` samples that were not served at all."""
        count = int(count)
        if count > 0:
            self.missed += count

    def recent(self):
        """Return the latenesses of the window, oldest first (a copy)."""
        n = min(self._n, self.window)
        if self._n <= self.window:
            return self._ring[:n].copy()
        i = self._n % self.window
        return np.concatenate([self._ring[i:], self._ring[:i]])

    def stats(self):
        """
        Recent and total figures, in milliseconds where times.

        Returns
        -------
        dict
            ``samples``, ``missed`` (totals), ``window`` (values in it),
            ``lateness_p50_ms``, ``lateness_p99_ms``, ``lateness_max_ms``
            (over the window; NaN when empty), ``lateness_max_total_ms``,
            ``late_over_warn`` (samples later than ``warn``, in total: the
            run's p99 is at most ``warn`` exactly when at most 1 % of its
            samples are, whatever the window saw) and ``warn_ms``.

        """
        lat = self.recent()
        if lat.size:
            p50, p99 = np.percentile(lat, [50, 99])
            mx = float(lat.max())
        else:
            p50 = p99 = mx = math.nan
        return dict(samples=self.samples, missed=self.missed,
                    window=int(lat.size),
                    lateness_p50_ms=1e3 * float(p50),
                    lateness_p99_ms=1e3 * float(p99),
                    lateness_max_ms=1e3 * mx,
                    lateness_max_total_ms=1e3 * self.max_lateness,
                    late_over_warn=self.over_warn,
                    warn_ms=1e3 * self.warn)

    def report(self):
        """
        Return ``(level, message, stats)`` for a periodic report.

        ERROR when samples were missed since the previous report, WARN
        when the recent p99 lateness exceeds ``warn``, else OK.
        """
        s = self.stats()
        self.recent_missed = self.missed - self._missed_at_report
        self._missed_at_report = self.missed
        s['missed_since_last_report'] = self.recent_missed
        if self.recent_missed > 0:
            return ERROR, '%d samples missed' % self.recent_missed, s
        if s['window'] and s['lateness_p99_ms'] > 1e3 * self.warn:
            return WARN, 'p99 lateness %.3f ms' % s['lateness_p99_ms'], s
        return OK, 'on time', s

    def summary(self):
        """Return a one-line summary of the totals and the window."""
        s = self.stats()
        return ('%d samples, %d missed, lateness p50 %.3f / p99 %.3f / max '
                '%.3f ms, %d later than %.3f ms'
                % (s['samples'], s['missed'], s['lateness_p50_ms'],
                   s['lateness_p99_ms'], s['lateness_max_total_ms'],
                   s['late_over_warn'], s['warn_ms']))
