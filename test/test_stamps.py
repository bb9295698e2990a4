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


"""core.stamps: a far-off stamp is refused, a real jump followed."""

from ff_snap_ros.core.stamps import ArrivalStampCheck, StampGate


def test_window_and_refusal():
    g = StampGate(ahead=10, behind=5)
    assert g.check(100) is None
    assert g.check(101) is None and g.check(99) is None
    assert 'samples from the stream' in g.check(10 ** 6)
    assert 'samples from the stream' in g.check(2 ** 31 * 200)
    assert g.check(102) is None and g.last == 102      # not derailed
    assert g.refused == 2 and g.jumps == 0
    assert g.check(90) is not None                     # too far back


def test_a_confirmed_jump_is_followed():
    g = StampGate(ahead=10, behind=5, confirm=3)
    g.check(100)
    assert g.check(5000) is not None
    assert g.check(5001) is not None
    assert g.check(5002) is None                       # three agree
    assert g.last == 5002 and g.jumps == 1
    assert g.check(5003) is None


def test_scattered_far_stamps_never_confirm():
    g = StampGate(ahead=10, behind=5, confirm=3)
    g.check(0)
    for k in (10 ** 6, 10 ** 9, 10 ** 6 + 500, 3 * 10 ** 9):
        assert g.check(k) is not None
    assert g.last == 0


def test_a_repeated_far_stamp_never_confirms_itself():
    """One bogus message sent three times is no stream: never followed."""
    g = StampGate(ahead=10, behind=5, confirm=3)
    g.check(0)
    for _ in range(5):
        assert g.check(10 ** 6) is not None
    assert g.last == 0 and g.jumps == 0
    assert g.check(1) is None


def test_arrival_stamps_are_checked_against_the_arrival_instant():
    c = ArrivalStampCheck(window_ns=10 ** 9)
    now = 1_700_000_000 * 10 ** 9 + 123
    assert c.check(now - 2_000_000, now) is None     # 2 ms transport
    assert c.check(now + 500, now + 1000) is None     # any phase: no grid
    assert c.check(0, now) is None                    # zero: "now"
    assert 'not the same clock' in c.check(12 * 10 ** 9, now)   # sim time
    assert 'not the same clock' in c.check(now + 2 * 10 ** 9, now)
    assert 'out of order' in c.check(now - 1_000_000, now + 2000)
    assert c.check(now + 600, now + 3000) is None     # newer again
    assert c.refused == 3 and c.last == now + 600
    c.reset()
    assert c.check(now - 1_000_000, now) is None
