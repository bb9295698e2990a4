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
Deterministic actuation: u[k] acts on ``[k Ts + D, (k+1) Ts + D)``.

The lockstep plant, the real-time plant and the offline loop share one
concept of the actuation delay D (:class:`core.plant.Actuation`); these
tests hold each to an independent piecewise integration, to each other, and
the delay-compensated feedforward to the undelayed loop.
"""

import dataclasses

import numpy as np
import pytest
from scipy.linalg import expm

from ff_snap_ros.core import control, experiment, loop
from ff_snap_ros.core import plant as pl
from ff_snap_ros.core import realtime as rt
from ff_snap_ros.core.errors import ConfigurationError

TS, N = 5e-3, 20
DELAYS = (0.0, 0.25e-3, 1.3e-3, 2.5e-3, 5e-3, 7.3e-3)


def piecewise_output(model, u, delay, ts=TS, n=N):
    """Fine output with u[k] on [k Ts + D, ...), by expm between events."""
    a, b, c = model.state_space()
    order = a.shape[0]
    aug = np.zeros((order + 1, order + 1))
    aug[:order, :order] = a
    aug[:order, order] = b

    def prop(x, dt, uu):
        e = expm(aug * dt)
        return e[:order, :order] @ x + e[:order, order] * uu

    x, t, out = np.zeros(order), 0.0, []
    events = [k * ts + delay for k in range(len(u))]
    for i in range(len(u) * n):
        target = i * ts / n
        for ev in [e for e in events if t < e <= target]:
            x = prop(x, ev - t, held(u, t, delay, ts))
            t = ev
        x = prop(x, target - t, held(u, t, delay, ts))
        t = target
        out.append(c @ x)
    return np.array(out)


def held(u, t, delay, ts):
    k = int(np.floor((t - delay) / ts + 1e-9))
    return u[k] if k >= 0 else 0.0


@pytest.mark.parametrize('delay', DELAYS)
def test_lockstep_plant_is_exact_for_any_delay(delay):
    model = pl.ModalModel()
    u = np.random.default_rng(1).standard_normal(24)
    sim = pl.PlantSimulator(model, TS, N, actuation_delay=delay)
    got = np.concatenate([sim.step(v).copy() for v in u])
    want = piecewise_output(model, u, delay)
    assert np.max(np.abs(got - want)) <= 1e-12 * np.max(np.abs(want))


def test_one_sample_option_is_a_delay_of_one_period():
    model = pl.ModalModel()
    u = np.random.default_rng(2).standard_normal(30)
    a = pl.PlantSimulator(model, TS, N, pl.PlantOptions(delay=True))
    b = pl.PlantSimulator(model, TS, N, actuation_delay=TS)
    for v in u:
        assert np.array_equal(a.step(v), b.step(v))


def test_delay_refuses_what_it_cannot_be():
    with pytest.raises(ConfigurationError, match='nanoseconds'):
        pl.Actuation(TS, 1.00000001e-3 + 1e-13)
    with pytest.raises(ConfigurationError, match='at most'):
        pl.Actuation(TS, 5 * TS)
    with pytest.raises(ConfigurationError, match='actuation_delay'):
        pl.Actuation(TS, -1e-3)
    with pytest.raises(ConfigurationError, match='coulomb'):
        pl.PlantSimulator(pl.ModalModel(), TS, N,
                          pl.PlantOptions(coulomb=0.1),
                          actuation_delay=0.1e-3)


def realtime_plant(delay, joints=1):
    plants = pl.joint_plants(pl.ModalModel(), joints, TS, N)
    return rt.RealtimePlant(plants, actuation_delay=delay)


@pytest.mark.parametrize('delay', (0.25e-3, 2.5e-3, 5e-3, 7.3e-3))
def test_realtime_on_time_commands_equal_the_lockstep_plant(delay):
    """Arrival anywhere before the instant: the same input, the same y."""
    ts_ns = round(TS * 1e9)
    rng = np.random.default_rng(3)
    u = rng.standard_normal((40, 2))
    plant = realtime_plant(delay, joints=2)
    plant.start(0)
    d_ns = round(delay * 1e9)
    fine = []
    for k in range(len(u)):
        # y[k] is measured at k Ts, u[k] arrives within (k Ts, k Ts + D].
        plant.sample(k)
        arrive = k * ts_ns + int(rng.integers(1, d_ns + 1))
        assert plant.command(k, arrive, u[k])
        fine.extend(plant.completed())
    end = len(u) * ts_ns + d_ns                    # every command acted
    plant.advance(end)
    fine.extend(plant.completed())
    got = np.concatenate([v for _, v in fine], axis=0)[:len(u) * N]
    sims = pl.joint_plants(pl.ModalModel(), 2, TS, N, actuation_delay=delay)
    want = np.concatenate([sims.step(v).T.copy() for v in u], axis=0)
    assert got.shape == want.shape
    assert np.max(np.abs(got - want)) <= 1e-9 * np.max(np.abs(want))
    c = plant.counters
    assert (c.commands_on_time, c.commands_late, c.late_arrivals) == \
        (len(u), 0, 0)
    assert 0 <= c.min_slack_ns < d_ns


def test_a_late_command_holds_the_previous_then_acts_at_the_next_instant():
    delay = 2e-3
    ts_ns, d_ns = round(TS * 1e9), round(delay * 1e9)
    plant = realtime_plant(delay)
    plant.start(0)
    assert plant.command(0, 1000, [1.0])
    plant.advance(ts_ns + d_ns + 1)                 # u[0] acted, u[1] due
    assert not plant.command(1, ts_ns + d_ns + 10, [2.0])   # late
    assert plant.u[0] == 1.0                        # previous held
    c = plant.counters
    assert (c.commands_late, c.late_arrivals) == (1, 1)
    assert c.max_lateness_ns == 10
    plant.advance(2 * ts_ns + d_ns + 1)             # u[2] missing too
    assert plant.u[0] == 2.0 and c.late_applied == 1
    assert plant.command(3, 3 * ts_ns + 5, [3.0])   # on time again
    plant.advance(3 * ts_ns + d_ns + 1)
    assert plant.u[0] == 3.0 and c.commands_on_time == 2


def test_a_late_command_is_superseded_by_the_one_due():
    delay = 5e-3
    ts_ns, d_ns = round(TS * 1e9), round(delay * 1e9)
    plant = realtime_plant(delay)
    plant.start(0)
    assert plant.command(0, 10, [1.0])
    plant.advance(ts_ns + d_ns + 1)
    assert plant.command(2, 2 * ts_ns + 10, [5.0])
    assert not plant.command(1, 2 * ts_ns + 20, [2.0])  # late, older
    plant.advance(2 * ts_ns + d_ns + 1)
    assert plant.u[0] == 5.0
    assert plant.counters.late_applied == 0


def test_commands_out_of_order_or_too_far_ahead_are_refused():
    plant = realtime_plant(1e-3)
    plant.start(0)
    assert plant.command(0, 10, [1.0])
    plant.advance(2_000_000)
    assert not plant.command(0, 2_000_010, [2.0])     # again: late
    plant.advance(7_000_000)           # u[1] missing: the late one acts
    assert plant.u[0] == 2.0
    assert not plant.command(1, 7_000_000, [3.0])     # late
    plant.advance(7_000_001)
    assert plant.u[0] == 2.0                           # until instant 2
    plant.advance(12_000_000)
    assert plant.u[0] == 3.0
    with pytest.raises(ValueError, match='sample 1 acts'):
        plant.command(0, 12_000_010, [1.0])
    with pytest.raises(ValueError, match='can wait'):
        plant.command(50, 7_000_020, [1.0])
    with pytest.raises(ValueError, match='finite'):
        plant.command(2, 7_000_030, [np.nan])
    with pytest.raises(ValueError, match='on arrival'):
        realtime_plant(None).command(0, 0, [1.0])
    with pytest.raises(ValueError, match='deterministically'):
        plant.input(7_000_040, [1.0])


def test_margins_with_delay_match_the_one_sample_delay():
    """D = Ts: ``z^-1 G_d``, the same loop as the one-sample option."""
    setup = experiment.paper_setup()
    b, a = control.design(setup.controller, setup.ts)
    w = np.array([1.0, 30.0, 300.0, 600.0])
    g0 = pl.frequency_response_d(setup.nominal, TS, w)
    g1 = pl.frequency_response_d(setup.nominal, TS, w, delay=TS)
    np.testing.assert_allclose(g1, g0 * np.exp(-1j * w * TS), rtol=1e-10)
    m0 = control.margins(setup.nominal, b, a, TS)
    m1 = control.margins(setup.nominal, b, a, TS, delay=2.5e-3)
    assert m1.stable and m1.phase_margin < m0.phase_margin
    assert m1.modulus_margin < m0.modulus_margin
    assert not control.margins(setup.nominal, b, a, TS, delay=10e-3).stable


def test_check_delay_refuses_an_unstable_loop_with_the_reason():
    setup = experiment.paper_setup()
    b, a = control.design(setup.controller, setup.ts)
    m = control.check_delay(setup.nominal, b, a, TS, 2.5e-3)
    assert m.stable
    with pytest.raises(ConfigurationError, match='unstable.*largest'):
        control.check_delay(setup.nominal, b, a, TS, 10e-3)


@pytest.mark.parametrize('delay', (0.25e-3, 2.5e-3, 5e-3))
def test_compensated_feedforward_is_as_good_as_no_delay(delay):
    """With compensation mr and PTC stay within 1.1x of D = 0 (else 10x)."""
    s0 = experiment.paper_setup()
    comp = dataclasses.replace(s0, actuation_delay=delay)
    unc = dataclasses.replace(s0, actuation_delay=delay,
                              compensated_delay=0.0)
    for method in ('mr', 'ptc'):
        rms0 = loop.run_method(s0, method).summary()['all']['rms']
        rms = loop.run_method(comp, method).summary()['all']['rms']
        bad = loop.run_method(unc, method).summary()['all']['rms']
        assert rms <= 1.1 * rms0, method
        assert bad >= 10 * rms0, method
    bd = loop.run_method(comp, 'bd').summary()['all']['rms']
    assert bd >= 50 * loop.run_method(comp, 'mr').summary()['all']['rms']


def test_setup_delay_survives_replace():
    s = experiment.paper_setup(actuation_delay=2.5e-3)
    assert s.compensation == 2.5e-3
    s2 = dataclasses.replace(s, actuation_delay=1e-3)
    assert s2.compensation == 1e-3
    s3 = dataclasses.replace(s, compensated_delay=0.0)
    assert (s3.actuation_delay, s3.compensation) == (2.5e-3, 0.0)
