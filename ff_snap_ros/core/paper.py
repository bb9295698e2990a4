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
The paper's experiment, as constants: the one place they are written.

Mae, van Haren, Ohnishi, Oomen and Fujimoto, IFAC-PapersOnLine 55(37),
2022, section 4: a two-inertia stage ``G(s) = 1/(m s^2) + k/(m (s^2 +
2 zeta w s + w^2))`` with m = 0.0004, k = -1, zeta = 0.01, w = 2 pi 54
rad/s, controlled at Ts = 5 ms, the error judged on a 250 us grid, and a
back-and-forth snap-limited move.  Everything else (the plant model's
defaults, the controller's nominal mass, the nodes' parameter defaults, the
offline setup) reads these names.
"""

import math

__all__ = ['ACTUATION_DELAY_PERIODS', 'CONTROLLER', 'FINE_BATCH', 'MODAL', 'MOVE',
           'PREVIEW', 'SUBSTEPS', 'TS']

#: Control period [s].
TS = 5e-3

#: Fine-grid points per period: e(t) on a 250 us grid.
SUBSTEPS = 20

#: The two-inertia stage (eq. 3): mass [kg], mode gain, damping, frequency.
MODAL = dict(m=4e-4, k=(-1.0,), zeta=(0.01,), omega=(2 * math.pi * 54.0,))

#: The back-and-forth move: distances [rad], bounds on |v|, |a|, |jerk|,
#: |snap|, dwell after each move [s], rest before the first [s].
MOVE = dict(moves=(0.05, -0.05), v=0.5, a=20.0, j=2000.0, d=4e5,
            dwell=0.3, start_delay=0.05, repeat=1, quantize=False)

#: The feedback K (core.control.ControllerDesign): rigid-body crossover
#: [Hz], lead ratio, integrator zero at wc/beta.
CONTROLLER = dict(bandwidth=8.0, alpha=3.0, beta=5.0)

#: Reference samples trajectory_node publishes ahead of the due sample:
#: twice the highest mr order of the default basis (4).
PREVIEW = 8

#: Whole periods per fine-grid message (``fine_batch``): the preview, so
#: trajectory_node sends each batch as soon as it is final; 40 ms of
#: delay for the logger's live error, an eighth of the messages.
FINE_BATCH = PREVIEW

#: Samples per message of the loop's block streams (the reference, u_ff,
#: the logger's copy of u): the fine grid's batch, so trajectory_node wakes
#: once per block for both; only y[k] and u[k] travel once per sample.
BLOCK = FINE_BATCH

#: The actuation delay D of the real-time loop, in periods: u[k] acts at
#: k Ts + D, the next sample instant.  Not the paper's (its experiment has
#: D = 0, and so has the offline setup); the nodes' default in real time,
#: chosen from the measured time from k Ts to a command's arrival
#: (docs/actuation.md): a command is then late only when the loop misses
#: its period.
ACTUATION_DELAY_PERIODS = 1

#: Runtime goals switch on multiples of this many samples from the
#: reference's start, so the mr differentiator's lifted frames (n = 2 for
#: acceleration, n = 4 for snap; 4 is their lcm) stay aligned with the
#: moves: a move that starts between frames loses mr's exactness (3.4x the
#: RMS error for an odd start sample, measured in test_goals_node).
GOAL_FRAME = 4
