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
What JTC's interpolation does to the feedforward, by point spacing.

The paper's experiment (1 joint, mr, physical theta) with u_ff sent to the
offline model of a JointTrajectoryController (``ff_snap_ros.core.jtc``),
one point per sample ("naive") or two ("two-point", the one
feedforward_node uses), at several controller rates, stamp offsets and
clock phases.  Prints the markdown table of ``docs/ros2_control.md``,
section 7; ``test/test_jtc.py`` checks its key rows.

Usage: ``python bench/jtc_interpolation.py`` (with the install sourced;
about 5 s).
"""

from ff_snap_ros.core import experiment, jtc, loop

MS = 1_000_000

#: rate [Hz], lead (effort-only: True), spacing, stamp offset, phase [ns]
CASES = [
    (1000, True, 'naive', 0, 0),
    (1000, True, 'naive', MS, 0),
    (1000, True, 'zoh', 0, 0),
    (1000, True, 'zoh', MS, 0),
    (1000, False, 'naive', 0, 0),
    (1000, False, 'zoh', 0, 0),
    (1000, True, 'naive', MS, MS // 2),
    (1000, True, 'zoh', MS, MS // 2),
    (4000, True, 'naive', MS // 4, 0),
    (4000, True, 'zoh', MS // 4, 0),
    (200, True, 'naive', 0, 0),
    (200, True, 'naive', 5 * MS, 0),
    (200, True, 'zoh', 0, 0),
    (200, True, 'zoh', 5 * MS, 0),
]


def main():
    """Print the table."""
    setup = experiment.paper_setup()
    ideal = loop.run_method(setup, 'mr')
    print('| JTC rate | command interfaces | spacing | jtc_stamp_offset '
          '| clock phase | RMS(Δu) / RMS(u_ff) | max \\|Δu\\| [N] '
          '| RMS e [rad] | RMS e / ZOH |')
    print('|---|---|---|---|---|---|---|---|---|')
    position = 0.0
    for rate, lead, spacing, offset, phase in CASES:
        r = jtc.effort_study(setup, 10 ** 9 // rate, spacing, lead, offset,
                             phase, ideal=ideal)
        position = max(position, r['position_max'])
        print('| %d Hz | %s | %s | %g ms | %g ms | %.3f | %.2e | %.3g '
              '| %.1f |' % (
                  rate, 'effort' if lead else 'position, effort',
                  'two-point' if spacing == 'zoh' else 'naive',
                  offset / MS, phase / MS, r['du_rms'] / r['u_rms'],
                  r['du_max'], r['e_rms'], r['e_rms'] / r['e_ideal']))
    print('\nZOH u_ff in the same loop: RMS e = %.3g rad; RMS u_ff = %.3g N'
          % (r['e_ideal'], r['u_rms']))
    print('Position setpoints, every row: max |desired - r(t - offset)| = '
          '%.2g rad' % position)


if __name__ == '__main__':
    main()
