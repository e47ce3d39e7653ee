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
The stream policy (damper_ros.core.stream.LiveStepper), without ROS.

The node feeds the stepper the receipt time of each sample and the time of each
tick; these tests feed the same calls directly, in the order a lockstep DDS test
produces them: sample k at ``start + k period``, then the tick at
``start + (k + 1) period`` (timer mode), or the sample alone (input mode).
"""

import math

from damper_ros.core.cases import CASES
from damper_ros.core.params import ModelParams, NodeSettings
from damper_ros.core.simulate import run_samples
from damper_ros.core.stream import ERROR, LiveStepper, OK, Verdict, WARN
import numpy as np
import pytest

T0 = 1_000_000_000_000  # 1000 s
MS = 1_000_000


def case_samples(case, n, period=1e-3):
    c = CASES[case]
    return [c.u_m(k * period) for k in range(n)]


class Driver:
    """A stepper with a log and the outputs it gave, driven as the node drives it."""

    def __init__(self, **settings):
        self.logs = []
        self.st = LiveStepper(
            ModelParams(),
            NodeSettings(**settings),
            log=lambda level, msg: self.logs.append((level, msg)),
        )
        self.F = []
        self.mark = self.st.counters.copy()

    def tick(self, t):
        out = self.st.on_tick(t)
        if out is not None:
            self.F.append(out.F)
        return out

    def sample(self, t, u):
        verdict, out = self.st.on_sample(t, u)
        if out is not None:
            self.F.append(out.F)
        return verdict

    def lockstep(self, samples, period=MS, start=T0):
        for k, u in enumerate(samples):
            assert self.sample(start + k * period, u) is Verdict.ACCEPTED
            self.tick(start + (k + 1) * period)

    def lockstep_input(self, samples, period=MS, start=T0):
        for k, u in enumerate(samples):
            assert self.sample(start + k * period, u) is Verdict.ACCEPTED

    def health(self, now):
        return self.st.health(now, self.st.counters.minus(self.mark))


def test_timer_stream_equals_the_replay_and_steps_ten_per_tick():
    d = Driver()
    assert d.tick(T0) is None  # nothing before the first sample
    samples = case_samples(2, 400)
    d.lockstep(samples)
    ref = run_samples(ModelParams(), [k * 1e-3 for k in range(400)], samples)
    np.testing.assert_allclose(d.F, ref['F_d'][::10], rtol=1e-12, atol=1e-9)
    assert d.st.counters.steps == 10 * 399 and d.st.counters.published == 400
    assert ref['proj_u'].any() and ref['proj_l'].any()


def test_input_mode_sparse_samples_never_lag():
    """Samples 10.05 ms apart (100.5 steps, max_substeps 100): each output at its sample's time."""
    d = Driver(step_on='input')
    period = 10_050_000
    samples = [0.001 * (1 if k % 2 else -1) for k in range(40)]
    d.lockstep_input(samples, period=period)
    st = d.st
    assert st.model_ns > T0 + 39 * period - st.params.dt_ns  # caught up with the last sample
    assert st.counters.dropped_steps > 0 and st.counters.overruns > 0
    assert len(d.F) == 40
    assert all(F * u > 0 for F, u in zip(d.F[1:], samples[1:])), list(zip(d.F, samples))


def test_input_mode_resumes_after_stale_gap_without_impulse():
    d = Driver(step_on='input', input_timeout=0.05)
    samples = case_samples(3, 100)
    d.lockstep_input(samples)
    t = T0 + 100 * MS
    h = d.health(t + 200 * MS)
    assert h.level == WARN and h.state == 'stale'
    F_rest = d.st.damper.force(0.0)
    d.lockstep_input([samples[-1] + 0.05] * 2, start=t + 201 * MS)
    assert d.st.counters.reanchors == 1
    # translated, not kicked: a 0.05 m jump taken as motion over 1 ms would be tens of kN
    assert d.F[-2] == pytest.approx(F_rest, rel=1e-12, abs=1e-9)
    assert abs(d.F[-1] - F_rest) < 1.0


def test_stale_input_holds_and_resumes_without_impulse():
    d = Driver(input_timeout=0.05)
    samples = case_samples(3, 200)
    d.lockstep(samples)
    t = T0 + 200 * MS
    F_before = d.F[-1]
    for k in range(1, 201):  # 0.2 s without samples: ticks go on with u_m held
        d.tick(t + k * MS)
    assert d.st.stale and d.health(t + 200 * MS).level == WARN
    warnings = [m for level, m in d.logs if level == WARN and 'stale' in m]
    assert len(warnings) == 1 and 'holding u_m' in warnings[0]  # logged once, not every tick
    held = d.F[-150:]
    assert all(abs(F) <= abs(F_before) + 1.0 for F in held)  # the damper relaxes, no push
    t += 200 * MS
    d.lockstep([samples[-1] + 0.05] * 2, start=t)
    assert d.st.counters.reanchors == 1 and not d.st.stale
    assert max(abs(F - held[-1]) for F in d.F[-2:]) < 1.0
    d.mark = d.st.counters.copy()
    assert d.health(t + 2 * MS).level == OK


def test_stalled_source_then_burst_is_its_mean_slope_not_a_spike():
    """A source stalls 20 ms, then bursts its backlog: one segment of the true mean slope."""
    d = Driver()
    samples = case_samples(2, 200)
    d.lockstep(samples[:100])
    for k in range(101, 121):  # 20 ticks without a sample
        d.tick(T0 + k * MS)
    assert d.health(T0 + 120 * MS).level == WARN
    assert 'behind the clock' in '; '.join(d.health(T0 + 120 * MS).messages)
    for u in samples[100:121]:  # the backlog, all at once
        d.sample(T0 + 120 * MS, u)
    d.tick(T0 + 121 * MS)
    d.lockstep(samples[121:], start=T0 + 121 * MS)
    kept = list(range(100)) + list(range(120, 200))  # the knots the stepper kept
    ref = run_samples(ModelParams(), [k * 1e-3 for k in kept], [samples[k] for k in kept])
    c = d.st.counters
    assert c.steps == 10 * 199 and c.dropped_steps == 0 and c.overruns == 2
    F_ref = ref['F_d'][::10]
    np.testing.assert_allclose(d.F[:100], F_ref[:100], rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(d.F[-70:], F_ref[-70:], rtol=1e-9, atol=1e-6)
    true = run_samples(ModelParams(), [k * 1e-3 for k in range(200)], samples)
    assert max(abs(F) for F in d.F) <= 1.05 * float(np.max(np.abs(true['F_d'])))


def test_far_behind_drops_the_backlog_by_a_translation():
    d = Driver()
    samples = case_samples(2, 500)
    d.lockstep(samples[:100])
    F_before = d.F[-1]
    d.tick(T0 + 400 * MS)  # 3000 steps due; 1100 may be carried; 100 per tick
    c = d.st.counters
    assert c.dropped_steps == 2900 and c.overruns == 1
    assert d.st.model_ns == T0 + 400 * MS
    assert abs(d.F[-1]) <= abs(F_before)
    h = d.health(T0 + 400 * MS)
    assert h.level == WARN and '2900 model steps dropped' in '; '.join(h.messages)
    d.lockstep(samples[400:], start=T0 + 400 * MS)
    assert c.reanchors == 1 and all(map(math.isfinite, d.F))
    led = d.st.damper.ledger_u
    assert abs(led.residual - led.P) <= 1e-9 * max(1.0, abs(led.E))


def test_bad_samples_are_rejected_with_their_reason_and_leave_the_state():
    d = Driver(max_displacement=0.5, max_velocity=5.0)
    d.lockstep(case_samples(3, 30))
    dm = d.st.damper
    state = (dm.U_u, dm.V_u, dm.n)
    t = T0 + 30 * MS
    verdicts = [d.sample(t, u) for u in (math.nan, math.inf, -math.inf, 0.6, -3.0, 1e300, 0.3)]
    assert verdicts == [Verdict.NONFINITE] * 3 + [Verdict.DISPLACEMENT] * 3 + [Verdict.VELOCITY]
    c = d.st.counters
    assert (c.rejected_nonfinite, c.rejected_displacement, c.rejected_velocity) == (3, 3, 1)
    assert (dm.U_u, dm.V_u, dm.n) == state
    h = d.health(t)
    assert h.level == WARN and '7 samples rejected' in h.messages
    d.lockstep(case_samples(3, 40)[30:], start=t)
    assert all(map(math.isfinite, d.F)) and max(map(abs, d.F)) < 1e4


def test_clock_going_backwards_reanchors():
    d = Driver()
    d.lockstep(case_samples(3, 50))
    back = T0 - 5_000_000_000
    d.lockstep([0.01, 0.0101, 0.0102], start=back)
    assert d.st.counters.clock_jumps == 1
    assert any('clock went backwards' in m for _, m in d.logs)
    assert d.st.damper.n < 50
    assert all(map(math.isfinite, d.F)) and max(map(abs, d.F)) < 1e4


def test_parameters_apply_from_the_next_tick_and_reset_restores():
    d = Driver()
    d.lockstep(case_samples(3, 10))
    d.st.set_params(ModelParams(K_u=30000.0))
    assert d.st.damper.coef.upper.K == 25240.0
    d.lockstep(case_samples(3, 11)[10:], start=T0 + 10 * MS)
    assert d.st.damper.coef.upper.K == 30000.0
    u = d.st.reset(T0 + 12 * MS)
    dm = d.st.damper
    assert u == pytest.approx(case_samples(3, 11)[10]) and dm.n == 0 and dm.V_u == 0.0
    assert LiveStepper(ModelParams(), NodeSettings()).reset(T0) is None  # nothing yet


def test_hydraulic_lock_and_waiting_are_reported():
    d = Driver()
    assert d.health(T0).state == 'waiting' and d.health(T0).level == WARN
    d.lockstep([0.0])
    dm = d.st.damper
    dm.U_u, dm.U_l = dm.u_m + dm.coef.ch_u.rel_lo, dm.u_m + dm.coef.ch_l.rel_hi  # both closed
    dm._update_main()
    h = d.health(T0 + MS)
    assert h.level == ERROR and any('hydraulic lock' in m for m in h.messages)


def test_replay_with_the_live_rules_applies_them_and_without_does_not():
    """damper_sim --input --live: a 300 ms gap in a recording is held, then re-anchored."""
    t = [k * 1e-3 for k in range(100)] + [0.4 + k * 1e-3 for k in range(100)]
    u = case_samples(3, 100) + [x + 0.02 for x in case_samples(3, 100)]
    plain = run_samples(ModelParams(), t, u)
    live = run_samples(ModelParams(), t, u, settings=NodeSettings(), live=True)
    gap_p = (plain['t'] > 0.2) & (plain['t'] < 0.39)
    gap_l = (live['t'] > 0.2) & (live['t'] < 0.39)
    # without the rules the gap is a ramp of 20 mm over 0.3 s, every sample a knot
    assert np.max(np.abs(np.diff(plain['u_m']))) < 1e-4
    assert np.all(plain['v_m'][gap_p] == pytest.approx(0.02 / 0.301, rel=0.05))
    # with them u_m is held (v_m = 0) once the input is stale, and the resume is one translation
    assert np.all(live['v_m'][gap_l] == 0.0)
    jumps = np.abs(np.diff(live['u_m']))
    assert np.sum(jumps > 1e-3) == 1 and np.max(jumps) == pytest.approx(u[100] - u[99], rel=1e-9)
