# Copyright 2026 damper_ros maintainers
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
Sample times from stamps (damper_ros.core.stamps), against publishers simulated here.

A simulated publisher samples at known instants and stamps each sample when it publishes:
a small jitter on every stamp, 5 % of the samples 0-2 ms late, as a real controller's are.
"""

from damper_ros.core.stamps import LowerEnvelope, OffsetEstimator, SampleClock, SampleTimes
import numpy as np
import pytest

T0 = 1_797_000_000_000_000_000  # a wall-clock origin, ns: beyond what a float holds exactly
P = 1_000_000  # 1 kHz


def stamps(true_ns, rng, late_share=0.05, late_ns=2_000_000, jitter_ns=30_000):
    """Return the source stamps of samples taken at ``true_ns``: jittered, some late."""
    d = rng.uniform(0, jitter_ns, len(true_ns))
    late = rng.random(len(true_ns)) < late_share
    d[late] += rng.uniform(0, late_ns, late.sum())
    return [int(t + x) for t, x in zip(true_ns, d)]


def run(clock, ks, s):
    return np.array([clock.update(int(k), int(x)) for k, x in zip(ks, s)], dtype=np.int64)


def test_clock_recovers_a_jittered_drifting_lossy_publisher():
    rng = np.random.default_rng(1)
    n = 10_000
    ks = np.arange(n)
    keep = rng.random(n) > 0.02  # 2 % lost at random
    keep[4000:4020] = False  # and a run of 20
    ks = ks[keep]
    # the publisher's clock runs 80 ppm fast and its rate wanders slowly (2 ppm per second)
    t_s = ks * 1e-3
    true = T0 + np.round(ks * P * (1 + 80e-6) + 1e3 * t_s**2).astype(np.int64)
    s = stamps(true, rng)
    c = SampleClock()
    out = run(c, ks, s)
    locked = ks >= 1000  # one second to lock
    err = np.abs(out[locked] - true[locked])
    assert err.max() <= 20_000, f'max error {err.max()} ns'
    consecutive = np.diff(ks[locked]) == 1
    spacing = np.diff(out[locked])[consecutive]
    assert np.max(np.abs(spacing / (P * (1 + 80e-6)) - 1)) <= 1e-3
    st = c.state()
    k_mid = ks[-1] - 1000  # the middle of the fit's window; the rate wanders 2 ppm per second
    period = P * (1 + 80e-6) + 2e-3 * k_mid  # ns: d/dk of the true instants
    assert st.locked and st.rate_hz == pytest.approx(1e9 / period, rel=2e-6)
    # the raw stamps are what the node would use without the clock: up to 2 ms off
    assert np.max(np.array(s)[locked] - true[locked]) > 1_000_000


def test_clock_with_a_fixed_rate_and_before_the_lock_gives_the_stamps():
    rng = np.random.default_rng(2)
    ks = np.arange(3000)
    true = T0 + ks * P
    s = stamps(true, rng)
    c = SampleClock(rate_hz=1000.0)
    out = run(c, ks, s)
    first = LowerEnvelope.MIN_POINTS - 1
    assert list(out[:first]) == s[:first]  # before the first fit: the stamps themselves
    assert np.abs(out[1000:] - true[1000:]).max() <= 20_000
    assert c.state().rate_hz == 1000.0


def test_a_change_of_rate_and_a_pause_resynchronise():
    rng = np.random.default_rng(3)
    k1 = np.arange(3000)
    t1 = T0 + k1 * P
    k2 = np.arange(3000, 6000)  # the same writer, now at 500 Hz
    t2 = t1[-1] + (k2 - 2999) * 2 * P
    k3 = np.arange(6000, 9000)  # a pause of 0.5 s, then 500 Hz again
    t3 = t2[-1] + 500_000_000 + (k3 - 6000) * 2 * P
    ks = np.concatenate([k1, k2, k3])
    true = np.concatenate([t1, t2, t3])
    c = SampleClock()
    out = run(c, ks, stamps(true, rng))
    assert c.state().resyncs >= 2
    for start in (3000 + 2000, 6000 + 2000):  # 2000 samples (4 s at 500 Hz) after each change
        seg = slice(start, start + 1000)
        assert np.abs(out[seg] - true[seg]).max() <= 20_000, start
    assert c.state().rate_hz == pytest.approx(500.0, rel=1e-4)


def test_an_irregular_publisher_is_not_locked_and_keeps_its_stamps():
    rng = np.random.default_rng(4)
    ks = np.arange(5000)
    true = T0 + np.cumsum(rng.uniform(0.3, 1.7, len(ks)) * P).astype(np.int64)
    s = stamps(true, rng)
    c = SampleClock()
    run(c, ks, s)
    assert not c.state().locked and c.state().residual_ns > 5 * P  # many periods (bound: 1)
    # the policy falls back to the source stamps once the window holds four blocks, and says so
    logs = []
    times = SampleTimes('clock', log=lambda level, msg: logs.append((level, msg)))
    out = [times.time_of(x + 10_000, x, int(k), now_ns=x + 20_000) for k, x in zip(ks, s)]
    assert times.state().in_use == 'source'
    assert out[300:] == [x + 10_000 for x in s[300:]]  # the source stamp, mapped by the offset
    assert [lv for lv, m in logs if 'fit no clock' in m] == [1]  # one WARN line


def test_offset_estimator_maps_an_offset_drifting_clock_and_never_into_the_future():
    rng = np.random.default_rng(5)
    n = 10_000
    local_true = T0 + np.arange(n) * P  # the instants in the receiver's clock
    source = np.round(3_200_000_000 + local_true * (1 + 50e-6)).astype(np.int64)  # 50 ppm
    delay = 50_000 + rng.exponential(20_000, n)
    late = rng.random(n) < 0.05
    delay[late] += rng.uniform(0, 2_000_000, late.sum())
    receipt = (local_true + delay).astype(np.int64)
    est = OffsetEstimator()
    mapped = np.array([est.local(int(a), int(b)) for a, b in zip(source, receipt)])
    assert np.all(mapped <= receipt)
    # after the first fit: the sample's instant plus the least transport delay, within 20 us
    err = mapped[1000:] - (local_true[1000:] + 50_000)
    assert np.abs(err).max() <= 20_000, np.abs(err).max()


def test_a_stalled_publisher_keeps_its_clock():
    """A controller stalls for 30 ms every 200 ms and then publishes its backlog at once."""
    rng = np.random.default_rng(7)
    ks = np.arange(6000)
    true = T0 + ks * P
    s = np.array(stamps(true, rng), dtype=np.int64)
    for start in range(300, len(ks), 200):
        stall = slice(start, start + 30)
        s[stall] = np.maximum(s[stall], true[start] + 30 * P + np.arange(30) * 10_000)
    c = SampleClock()
    out = run(c, ks, [int(x) for x in s])
    assert c.state().locked and c.state().resyncs == 0
    assert np.abs(out[1000:] - true[1000:]).max() <= 20_000
    assert np.max(s[1000:] - true[1000:]) >= 29 * P  # what the stamps alone would give


def test_a_loaded_publisher_keeps_its_clock():
    """
    The publisher falls behind by 1.5-3 ms for 400 ms (a loaded machine slows it down).

    Whole blocks of its stamps are late, a fifth of the window's: the clock proven on a full
    window is kept (one WARN line) and not tilted (timed by the late source stamps instead,
    the spacings went from -1.9 to 3.7 ms).
    """
    rng = np.random.default_rng(11)
    ks = np.arange(8000)
    true = T0 + ks * P
    s = np.array(stamps(true, rng), dtype=np.int64)
    lag = np.zeros(len(ks))
    lag[3000:3400] = 1.5e6 + 1.5e6 * np.abs(np.sin(np.arange(400) / 37.0))
    s = np.maximum(s, (true + lag).astype(np.int64) + rng.integers(0, 30_000, len(ks)))
    logs = []
    times = SampleTimes('clock', log=lambda level, msg: logs.append(msg))
    out = np.array([times.time_of(int(x) + 50_000, int(x), int(k), now_ns=int(x) + 60_000) or 0
                    for k, x in zip(ks, s)])
    assert times.state().in_use == 'clock'
    assert len(logs) == 1 and 'keeping the clock' in logs[0]
    assert np.abs(out[1000:] - true[1000:] - 50_000).max() <= 20_000
    assert np.abs(np.diff(out[1000:]) - P).max() <= 0.01 * P
