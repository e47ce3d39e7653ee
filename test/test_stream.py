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
import os

from damper_ros.core import stamps
from damper_ros.core.cases import CASES
from damper_ros.core.params import ModelParams, NodeSettings
from damper_ros.core.simulate import force_error, run_samples
from damper_ros.core.stream import ERROR, FIRST_WAIT_NS, LiveStepper, OK, Verdict, WARN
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
            NodeSettings(**{'input_stamp': 'receipt', **settings}),  # times are receipt times
            log=lambda level, msg: self.logs.append((level, msg)),
        )
        self.F = []
        self.mark = self.st.counters.copy()

    def tick(self, t):
        outs = self.st.on_tick(t)
        self.F.extend(o.F for o in outs)
        return outs[-1] if outs else None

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


def test_input_mode_steps_each_sparse_interval_whole():
    """
    Samples 10.05 ms apart (100.5 steps, max_substeps 100): each interval is stepped whole.

    Input mode steps a sample's whole interval up to the stale bound, so a slow publisher
    loses nothing; each output is at its sample's time and equals the offline replay.
    """
    d = Driver(step_on='input')
    period = 10_050_000
    samples = [0.001 * (1 if k % 2 else -1) for k in range(40)]
    d.lockstep_input(samples, period=period)
    st = d.st
    assert st.model_ns > T0 + 39 * period - st.params.dt_ns  # caught up with the last sample
    assert st.counters.dropped_steps == 0 and st.counters.overruns == 0
    ref = run_samples(ModelParams(), [k * period * 1e-9 for k in range(40)], samples)
    rows = [min(k * period // st.params.dt_ns, len(ref) - 1) for k in range(40)]
    assert d.F == pytest.approx([ref['F_d'][j] for j in rows], rel=1e-12, abs=1e-9)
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
    # running again, but the period that held the gap says so (a status between two
    # diagnostics periods would miss a shorter gap)
    h = d.health(t + 2 * MS)
    assert h.state == 'running' and h.level == WARN, h
    assert 'input went stale in the last period (1x' in '; '.join(h.messages)
    assert d.st.counters.stale_episodes == 1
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


def test_a_stalled_node_steps_through_the_backlog_its_samples_hold():
    """
    The node, not the input, stalls 300 ms (a GC pause): the samples are all there after it.

    The backlog (3000 steps, beyond the 1100 that a stale input's lag may carry) is
    stepped through, 1100 steps a tick, and nothing is dropped: every force published is
    the offline replay's at its model time (a drop's translation gave 1.5x the offline
    max|F| on a vehicle run).
    """
    st = LiveStepper(ModelParams(), NodeSettings(input_stamp='receipt'), knots='sample')
    samples = case_samples(2, 700)
    outs = []
    for k, u in enumerate(samples):
        assert st.on_sample(T0 + k * MS, u)[0] is Verdict.ACCEPTED
        if not 100 <= k < 400:  # no tick for 300 ms; the samples keep their times
            outs += st.on_tick(T0 + (k + 1) * MS)
    c = st.counters
    assert c.dropped_steps == 0 and c.overruns >= 3
    assert st.model_ns == T0 + 699 * MS  # caught up
    ref = run_samples(ModelParams(), [k * 1e-3 for k in range(700)], samples)
    t = np.array([(o.t_ns - T0) * 1e-9 for o in outs])
    F = np.array([o.F for o in outs])
    assert len(F) > 390 and np.all(np.isfinite(F))
    err = force_error(ref['t'], ref['F_d'], t, F, ModelParams().dt)
    assert np.max(err) <= 1e-6 * np.max(np.abs(ref['F_d'])), np.max(err)


def test_far_behind_drops_the_backlog_by_a_translation():
    """A tick 2.5 s late: a hold beyond REWIND_SPAN_NS is bridged by a translation."""
    d = Driver()
    samples = case_samples(2, 500)
    d.lockstep(samples[:100])
    F_before = d.F[-1]
    d.tick(T0 + 2600 * MS)  # 25000 steps due; 1100 may be carried; 100 per tick
    c = d.st.counters
    assert c.dropped_steps == 24900 and c.overruns == 1
    assert d.st.model_ns == T0 + 2600 * MS
    assert abs(d.F[-1]) <= abs(F_before)
    h = d.health(T0 + 2600 * MS)
    assert h.level == WARN and '24900 model steps dropped' in '; '.join(h.messages)
    d.lockstep(samples[400:], start=T0 + 2600 * MS)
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


def test_parameters_apply_from_the_next_tick():
    d = Driver()
    d.lockstep(case_samples(3, 10))
    d.st.set_params(ModelParams(K_u=30000.0))
    assert d.st.damper.coef.upper.K == 25240.0
    d.lockstep(case_samples(3, 11)[10:], start=T0 + 10 * MS)
    assert d.st.damper.coef.upper.K == 30000.0


def test_a_reset_that_would_step_the_force_is_refused_and_one_at_rest_is_done():
    """~/reset while the rod moves would jolt the rig: refused, the state untouched."""
    moving = Driver()
    moving.lockstep(case_samples(2, 200))
    dm = moving.st.damper
    before = (dm.n, dm.U_u, dm.V_u, dm.U_l, dm.V_l)
    F = dm.force(moving.st.v_m)
    done, message = moving.st.reset(T0 + 200 * MS)
    assert not done and 'reset refused' in message and f'{F:.4g} N' in message
    assert (dm.n, dm.U_u, dm.V_u, dm.U_l, dm.V_l) == before
    still = Driver()
    still.lockstep([0.01] * 20)  # the rod held still from the start: F = 0
    done, message = still.st.reset(T0 + 20 * MS)
    assert done and message.startswith('reset: sub-pistons') and still.st.damper.n == 0
    assert LiveStepper(ModelParams(), NodeSettings()).reset(T0) == (
        True, 'nothing to reset: no displacement received yet')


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


def _jittered_arrivals(t_ns, rng, late_share=0.05, late_ns=3 * MS):
    """Arrival times of samples taken at ``t_ns``: in order, 0.1-0.3 ms late, some up to 3 ms."""
    d = rng.uniform(0.1 * MS, 0.3 * MS, len(t_ns))
    late = rng.random(len(t_ns)) < late_share
    d[late] += rng.uniform(0, late_ns, late.sum())
    return np.maximum.accumulate(np.asarray(t_ns) + d).astype(np.int64)


def _jittered_case(seed, n):
    """Return Case 2's sample instants, values and jittered arrival times."""
    stamps = [T0 + k * MS for k in range(n)]
    return stamps, case_samples(2, n), _jittered_arrivals(stamps, np.random.default_rng(seed))


@pytest.mark.parametrize('step_on', ['timer', 'input'])
def test_sample_knots_with_jittered_arrivals_equal_the_replay_on_the_stamps(step_on):
    """Each output is the offline model's force at the output's own model time, to 1e-9."""
    n = 600
    stamps, u, arrive = _jittered_case(6, n)
    st = LiveStepper(ModelParams(), NodeSettings(step_on=step_on), knots='sample')
    outs = []
    if step_on == 'input':
        for t, x in zip(stamps, u):
            outs.append(st.on_sample(t, x)[1])
    else:
        k = 0
        for tick in range(T0, int(arrive[-1]) + 2 * MS, MS):  # the node's 1 kHz ticks
            while k < n and arrive[k] <= tick:
                st.on_sample(stamps[k], u[k])
                k += 1
            outs.extend(st.on_tick(tick))
    outs = [o for o in outs if o is not None]
    ref = run_samples(ModelParams(), [(t - T0) * 1e-9 for t in stamps], u)
    idx = np.array([(o.t_ns - T0) // ModelParams().dt_ns for o in outs])
    F = np.array([o.F for o in outs])
    scale = np.max(np.abs(ref['F_d']))
    np.testing.assert_allclose(F, ref['F_d'][idx], rtol=1e-9, atol=1e-9 * scale)
    assert len(set(idx)) > 0.9 * n and scale > 100.0
    # receipt-time knots at the same ticks are what the jitter spoils: off by percent, against
    # the force of the latest sample's time (the simulated jitter here is milder than DDS's)
    if step_on == 'timer':
        rt = LiveStepper(ModelParams(), NodeSettings(), knots='tick')
        k, worst = 0, 0.0
        for tick in range(T0, int(arrive[-1]) + 2 * MS, MS):
            while k < n and arrive[k] <= tick:
                rt.on_sample(int(arrive[k]), u[k])
                k += 1
            o = (rt.on_tick(tick) or [None])[-1]
            if o is not None and k:
                j = min((stamps[k - 1] - T0) // ModelParams().dt_ns, len(ref) - 1)
                worst = max(worst, abs(o.F - ref['F_d'][j]))
        assert worst > 0.01 * scale


def test_sample_knots_refuse_an_earlier_sample_and_restart_on_a_new_timeline():
    st = LiveStepper(ModelParams(), NodeSettings(), knots='sample')
    for k in range(50):
        st.on_sample(T0 + k * MS, 0.001 * k)
        st.on_tick(T0 + k * MS + 500_000)
    assert st.on_sample(T0 + 49 * MS, 0.05)[0] is Verdict.ORDER  # the same time again
    assert st.on_sample(T0 + 48 * MS, 0.05)[0] is Verdict.ORDER
    assert st.counters.rejected_order == 2
    # a bag loop: the stamps start over, 10 s earlier
    back = T0 - 10_000_000_000
    assert st.on_sample(back, 0.0)[0] is Verdict.ACCEPTED
    out, = st.on_tick(T0 + 50 * MS)
    assert st.counters.clock_jumps == 1 and out.t_ns == back and st.damper.n == 0


def test_sample_knots_hold_when_stale_and_resume_without_impulse():
    st = LiveStepper(ModelParams(), NodeSettings(input_timeout=0.05), knots='sample')
    u = case_samples(3, 100)
    for k, x in enumerate(u):
        st.on_sample(T0 + k * MS, x)
        st.on_tick(T0 + k * MS + 200_000)
    t = T0 + 99 * MS  # the last sample
    for j in range(1, 101):  # 100 ms without samples: held, the model steps on to now
        out, = st.on_tick(t + j * MS + 200_000)
    assert st.stale and out.t_ns == t + 100 * MS + 200_000
    F_rest = st.damper.force(0.0)
    for j in range(2):  # resumed 20 mm away
        st.on_sample(t + 101 * MS + j * MS, u[-1] + 0.02)
        out, = st.on_tick(t + 101 * MS + j * MS + 200_000)
    assert st.counters.reanchors == 1 and not st.stale
    assert abs(out.F - F_rest) < 1.0  # a translation, not a 20 mm step in 1 ms


@pytest.mark.parametrize('late_ms', [0, 12, 250])
def test_a_late_tick_that_finds_the_input_stale_steps_the_hold_and_drops_nothing(late_ms):
    """
    Every force of the hold is the model's on u_m held, however late the tick that finds it.

    The tick that finds the input stale has the stale bound's steps to take (1000 at the
    defaults).  One late by more than ``max_substeps dt`` (a garbage collection, a busy core)
    dropped them by a translation, and the sub-pistons skipped that much relaxation: the
    4-joint vehicle test over DDS dropped 1013-3327 steps so at its stream's end.  The
    offline model here is the samples followed by u_m held.
    """
    st = LiveStepper(ModelParams(), NodeSettings(input_stamp='header'), knots='sample')
    n, dt_ns = 300, ModelParams().dt_ns
    u = case_samples(2, n)
    outs = []
    for k, x in enumerate(u):
        st.on_sample(T0 + k * MS, x)
        outs += st.on_tick(T0 + k * MS + 200_000)
    t_last, end = T0 + (n - 1) * MS, 400
    for j in range(1, end):
        if not 99 < j < 100 + late_ms:  # meanwhile the node does not run
            outs += st.on_tick(t_last + j * MS + 200_000)
    c = st.counters
    assert st.stale and c.stale_episodes == 1 and c.dropped_steps == 0, c
    assert outs[-1].t_ns == t_last + (end - 1) * MS + 200_000  # caught up with the clock
    hold_end = (t_last + end * MS - T0) * 1e-9
    ref = run_samples(ModelParams(), [k * 1e-3 for k in range(n)] + [hold_end], u + [u[-1]])
    idx = np.array([(o.t_ns - T0) // dt_ns for o in outs])
    assert all((o.t_ns - T0) % dt_ns == 0 for o in outs)
    scale = np.max(np.abs(ref['F_d']))
    np.testing.assert_allclose([o.F for o in outs], ref['F_d'][idx], rtol=1e-9,
                               atol=1e-9 * scale)


@pytest.mark.parametrize('per_tick', [10, 400], ids=['ten a tick', 'all at once'])
def test_a_stalled_writers_backlog_is_stepped_from_the_model_before_the_stall(per_tick):
    """
    A rig stalls 300 ms (beyond the stale bound), then sends its backlog.

    Its first samples are older than the stale bound when they come, so the input stays
    stale (u_m held, WARN) until one is fresh.  Then the model returns to its state when
    the input went stale and steps through the backlog at the samples' times: every force
    after that is the uninterrupted run's at its model time (a translation of the held
    model went on with the held stretch's relaxed sub-pistons: forces 20-45 % of the
    offline max|F| off for tens of ms).  The model never moves faster than the signal.
    """
    st = LiveStepper(ModelParams(), NodeSettings(input_timeout=0.05), knots='sample')
    n, stall = 700, 300
    u = case_samples(2, n)
    ref = run_samples(ModelParams(), np.arange(n) * 1e-3, np.array(u))
    outs, v = [], []

    def tick(now):
        outs.extend((o.t_ns, o.F, st.counters.rewinds) for o in st.on_tick(now))
        v.append(abs(st.v_m))

    for k in range(100):
        st.on_sample(T0 + k * MS, u[k])
        tick(T0 + k * MS + 200_000)
    now = T0 + 99 * MS + 200_000
    for _ in range(stall):  # the rig stalls: nothing comes, the input goes stale
        now += MS
        tick(now)
    assert st.stale
    k = 100
    while k < n:  # its backlog, per_tick samples a tick, until it has caught up
        for _ in range(per_tick):
            if k < n and T0 + k * MS <= now:
                st.on_sample(T0 + k * MS, u[k])
                k += 1
        now += MS
        tick(now)
    assert not st.stale and st.counters.rewinds == 1
    assert max(v) <= 1.01 * np.abs(np.diff(u)).max() / 1e-3
    t, F = np.array([(o[0], o[1]) for o in outs if o[2]]).T
    err = force_error(ref['t'], ref['F_d'], (t - T0) * 1e-9, F, 1e-4)
    assert len(t) > 200 and err.max() <= 1e-9 * np.abs(ref['F_d']).max()


def test_a_backlog_with_a_gap_beyond_the_stale_bound_is_bridged_by_a_translation():
    """The writer paused (a gap in its samples' own times): nothing knows that motion."""
    st = LiveStepper(ModelParams(), NodeSettings(input_timeout=0.05), knots='sample')
    u = case_samples(2, 700)
    for k in range(100):
        st.on_sample(T0 + k * MS, u[k])
        st.on_tick(T0 + k * MS + 200_000)
    now = T0 + 99 * MS + 200_000
    for _ in range(300):
        now += MS
        st.on_tick(now)
    for k in range(200, 400):  # the samples from 100 to 199 never come: a 100 ms gap
        st.on_sample(T0 + k * MS, u[k])
    out, = st.on_tick(now + MS)
    assert st.counters.rewinds == 0 and st.counters.reanchors >= 1 and not st.stale
    assert math.isfinite(out.F)


@pytest.mark.parametrize('capture', [
    'loaded_rig_rho835', 'loaded_rig_rho835_b', 'loaded_rig_rho835_c'])
def test_a_captured_loaded_rig_meets_the_gates(capture):
    """
    Streams captured over DDS: the HIL benchmark's rig beside a busy core (rho 835, 1 kHz).

    Their sequence numbers, source stamps and receipts as a second reader took them, and
    the rig's own record of each sample's instant and value (``test/data``).  Loaded, the
    rig publishes late in runs that then catch up in bursts.  In the first an 11 ms late
    run catches up at 20 kHz and ends in three samples at one lateness; in the second, late
    runs of one to three samples; in the third, late runs among the first 16 samples bend
    the young envelope as a wandering phase does.  By their stamps the runs of one lateness
    agree on a new phase, and the young stamps on no clock: re-synchronised or timed by
    their stamps, the bursts' samples were microseconds apart (47 % errors, forces of 27
    times the model's).  Their values keep to the clock's line, which places them: every
    force meets the HIL gates and nothing re-synchronises.  Timer mode, a tick every 1 ms,
    samples taken 0.3 ms after their receipt.
    """
    d = np.load(os.path.join(os.path.dirname(__file__), 'data', f'{capture}.npz'))
    params = ModelParams.from_mapping({'rho': 835.0})
    logs = []
    st = LiveStepper(params, NodeSettings(input_stamp='clock'),
                     log=lambda level, msg: logs.append((level, msg)))
    seq, source, receipt = d['seq'], d['source_ns'], d['receipt_ns']
    u = d['true_u'][seq - 1]
    order = np.argsort(receipt, kind='stable')
    lag, F, i = 300_000, [], 0
    for now in range(int(receipt.min()) + lag, int(receipt.max()) + 20 * MS, MS):
        while i < len(order) and receipt[order[i]] <= now - lag:
            j = order[i]
            st.on_message(float(u[j]), int(receipt[j]), int(source[j]), int(seq[j]), now_ns=now)
            i += 1
        F += [(o.t_ns, o.F) for o in st.poll(now) + st.on_tick(now)]
    ref = run_samples(params, (d['true_ns'] - d['true_ns'][0]) * 1e-9, d['true_u'])
    scale = np.abs(ref['F_d']).max()
    assert len(F) >= 0.99 * (receipt.max() - receipt.min()) / MS
    assert st.counters.resyncs == 0 and st.times.state().state == 'locked', logs
    assert max(abs(f) for _, f in F) <= 1.05 * scale
    t = (np.array([t for t, _ in F]) - d['true_ns'][0]) * 1e-9
    inside = (t >= 0) & (t <= ref['t'][-1])
    err = force_error(ref['t'], ref['F_d'], t[inside], np.array([f for _, f in F])[inside],
                      params.dt) / scale
    assert err.max() <= 0.05 and np.percentile(err, 99.9) <= 0.02, (err.max(), logs)


@pytest.mark.parametrize('poll_ms', [1, 10])
@pytest.mark.parametrize('capture', [
    'loaded_pause', 'loaded_pause_b', 'loaded_pause_c', 'loaded_pause_d'])
def test_a_captured_pause_beside_a_busy_core_stays_on_the_clock(capture, poll_ms):
    """
    Streams captured over DDS: the HIL pause row (200 ms at 1 s) beside a busy core, input mode.

    Their sequence numbers, source stamps, receipts and the node's clock at each, as the
    node took them, and the rig's own record of each sample's instant and value.  In the
    first a sample held after the pause comes before the run that agrees on the new phase,
    so the last release before that run was already after the pause: the pause was missed,
    the long hulls spanned it, and their tilted line replaced the period (6.1 times the
    offline max|F| 1.4 s later).  In the second the first samples after the pause come late
    by less and less and were taken for a publisher catching up: held on, ten of them went
    on the old clock, 200 ms before their instants (3.3 times).  In the third no three of
    the first twelve agree, and a gap of two periods let the poll put them on the old clock
    (3.3 times).  In the fourth a poll every 1 ms decided the first sample after the pause
    alone: a hull of one point, and the next sample, 2 ms late, tilted its line (2.2 times).
    The silence before the first held sample is the pause; after it a run at
    one spacing is the new phase, and held samples are the new phase's, all of them: every
    force stays in the offline range, the clock never falls back to the stamps, and after
    the pause's first samples every force meets the HIL gates.  The held samples are polled
    every 10 ms, as the node does, and every 1 ms.
    """
    d, st, logs, t, F, err = _replay_input_capture(capture, poll_ms)
    assert np.abs(F).max() <= 1.05
    assert st.counters.accepted == len(d['seq']) and st.counters.published == len(d['seq'])
    assert not any('source' in m for _, m in logs), logs
    assert any(level == WARN and 'pause' in m for level, m in logs), logs
    after = t > d['true_ns'][1020]  # the pause's first samples
    assert err[after].max() <= 0.05 and np.percentile(err[after], 99.9) <= 0.02, err.max()


@pytest.mark.parametrize('poll_ms', [1, 10])
def test_a_captured_catch_up_burst_at_the_start_gives_the_clock_no_period(poll_ms):
    """
    A stream captured over DDS (the HIL pause row beside a busy core): a burst at the start.

    The rig's first sample is on time; the next fifty come as it catches up, 15 us apart
    and up to 49 ms late, and the node, slow too, receives them 5 us apart.  The clock
    locked on the first sixteen, and its line was soon too high: two re-synchronisations in
    a row gave up the period and started a young hull inside the burst, whose line had a
    period of 15 us.  Samples taken 1 ms apart went 15 us apart: 179 kN against 853 N (220
    times, live and replayed alike).  No clock's period is under ``MIN_PERIOD_NS``: the
    young clock holds its samples until the burst is behind it (103 samples), and every
    force is within the offline range and within the HIL gates but the pause's first
    samples' (5.3 %, as in the other pause captures).  The first sample is received 51 ms
    after its stamp: answered at once at that receipt, its F = 0 (the model at rest) was
    labelled where the offline force is 97 % of its max; at its stamp, within the stale
    bound before the receipt, it is the model's start.
    """
    d, st, logs, t, F, err = _replay_input_capture('loaded_start_burst', poll_ms)
    assert np.abs(F).max() <= 1.05
    assert st.counters.accepted == len(d['seq']) and st.counters.published == len(d['seq'])
    assert not any('source' in m for _, m in logs), logs
    assert any('103 samples make a line' in m for _, m in logs), logs
    timed = (t < d['true_ns'][1000]) | (t > d['true_ns'][1020])
    assert err[timed].max() <= 0.05 and np.percentile(err[timed], 99.9) <= 0.02, err.max()


@pytest.mark.parametrize('poll_ms', [1, 10])
@pytest.mark.parametrize('young', ['FIRST_NS', 'four samples'])
def test_a_captured_late_sample_at_100_hz_is_placed_on_the_young_line(
        poll_ms, young, monkeypatch):
    """
    A stream captured over DDS (the HIL 100 Hz input row, quiet): the fifth sample is late.

    Its first four stamps lie 45-108 us after their instants; the fifth is published 0.8 ms
    late.  A young clock that locks on four samples (a shorter FIRST_NS) has five points
    when the fifth comes, and their mean abscissa is the middle vertex, where every slope
    between its two edges is a linear-programming line; the edge on the right (+63 us a
    period, from one sample's jitter) put the fifth sample 168 us after its instant, beyond
    a model step, where the offline force jumps by a fifth of its maximum at every 100 Hz
    sample: 14.9 %.  The mean of the two edges places it 26 us after.  The young clock as
    built holds the samples of FIRST_NS (ten here) and places the fifth on their line.
    Either way every force is within the HIL gates.
    """
    if young == 'four samples':
        monkeypatch.setattr(stamps, 'FIRST_NS', 30 * MS)
    d, st, logs, t, F, err = _replay_input_capture('quiet_100hz_late_fifth', poll_ms)
    assert st.counters.accepted == len(d['seq']) and st.counters.published == len(d['seq'])
    locked = '4 samples make a line' if young == 'four samples' else '10 samples make a line'
    assert any(locked in m for _, m in logs), logs
    late = t[:10] - d['true_ns'][:10]
    assert late.max() < 100_000, late  # within a model step of every instant
    assert err.max() <= 0.05 and np.percentile(err, 99.9) <= 0.02, err.max()


@pytest.mark.parametrize('poll_ms', [1, 10])
def test_a_captured_rig_stalled_after_its_first_sample_is_timed_at_its_instants(poll_ms):
    """
    A stream captured over DDS (the HIL oscillator row, 1 kHz, quiet): the rig stalls at once.

    Its first sample is stamped at its instant and received 85 ms later; the rig then sends
    the samples of the stall, 11-70 us apart, and catches up.  The young clock's line from
    the first sample to the 16th had a period of 5.7 ms; the 17th, before it, re-started
    the clock inside the run, whose line put samples taken 1 ms apart microseconds apart:
    forces of 45 times the offline max|F|.  The young clock waits while its newest samples
    come faster than a tenth of its line's period, and locks where the rig has caught up:
    every sample within a model step of its instant, every force within the HIL gates.
    """
    d, st, logs, t, F, err = _replay_input_capture('quiet_stall_after_first', poll_ms)
    assert st.counters.accepted == len(d['seq']) and st.counters.published == len(d['seq'])
    assert d['receipt_ns'][0] - d['source_ns'][0] > 80 * MS  # the capture is what it says
    assert not any('re-synchronised' in m for _, m in logs), logs
    # each model time within a step of its sample's placement, which is within a step of it
    assert np.abs(t - d['true_ns']).max() < 2 * ModelParams().dt_ns
    assert err.max() <= 0.05 and np.percentile(err, 99.9) <= 0.02, err.max()


def _replay_input_capture(capture, poll_ms):
    """
    Replay a stream captured over DDS through an input-mode stepper, polled every poll_ms.

    The capture holds each message's sequence number, source stamp, receipt and the node's
    clock when it was taken, and the rig's own record of each sample's instant and value.
    Return the capture, the stepper, its log, each force's model time and its share of the
    offline max|F|, and its error (:func:`force_error`) in that share.
    """
    d = np.load(os.path.join(os.path.dirname(__file__), 'data', f'{capture}.npz'))
    params = ModelParams()
    logs = []
    st = LiveStepper(params, NodeSettings(input_stamp='clock', step_on='input'),
                     log=lambda level, msg: logs.append((level, msg)))
    seq, out = d['seq'], []
    u = d['true_u'][seq - 1]
    poll = int(d['now_ns'][0])
    for j in range(len(seq)):
        now = int(d['now_ns'][j])
        while poll + poll_ms * MS < now:
            poll += poll_ms * MS
            out += st.poll(poll)
        out += st.on_message(float(u[j]), int(d['receipt_ns'][j]), int(d['source_ns'][j]),
                             int(seq[j]), now_ns=now)[1]
    out += st.poll(now + 50 * MS)  # the last ones held, if any
    ref = run_samples(params, (d['true_ns'] - d['true_ns'][0]) * 1e-9, d['true_u'])
    scale = np.abs(ref['F_d']).max()
    t = np.array([o.t_ns for o in out])
    F = np.array([o.F for o in out]) / scale
    err = force_error(ref['t'], ref['F_d'], (t - d['true_ns'][0]) * 1e-9, F * scale,
                      params.dt) / scale
    return d, st, logs, t, F, err


def test_max_force_clamps_counts_and_reports_and_is_off_by_default():
    samples = case_samples(2, 400)  # peaks near 806 N
    free = Driver()
    free.lockstep(samples)
    assert max(map(abs, free.F)) > 600.0 and free.st.counters.forces_clamped == 0
    d = Driver(max_force=500.0)
    d.lockstep(samples)
    assert max(map(abs, d.F)) == 500.0
    clamped = [a for a, b in zip(d.F, free.F) if abs(b) > 500.0]
    assert clamped and all(a == math.copysign(500.0, b)
                           for a, b in zip(d.F, free.F) if abs(b) > 500.0)
    assert all(a == b for a, b in zip(d.F, free.F) if abs(b) <= 500.0)  # below it: untouched
    assert d.st.counters.forces_clamped == len(clamped)
    h = d.health(T0 + 400 * MS)
    assert h.level == ERROR and any('clamped at max_force = 500 N' in m for m in h.messages)


# -- stamped input: JointState, sequence numbers, the tick grid ----------------------------


@pytest.mark.parametrize('step_on', ['timer', 'input'])
def test_joint_states_with_jittered_arrivals_equal_the_replay_on_their_stamps(step_on):
    """input_type joint_state: header.stamp times each sample, whatever its arrival."""
    n = 500
    stamps, u, arrive = _jittered_case(8, n)
    st = LiveStepper(ModelParams(), NodeSettings(step_on=step_on, input_type='joint_state',
                                                 joint_name='damper'))
    assert st.times.mode == 'header' and st.sample_knots
    names = ['wheel', 'damper']
    outs, k = [], 0
    for tick in range(T0, int(arrive[-1]) + 2 * MS, MS):
        while k < n and arrive[k] <= tick:
            verdict, o = st.on_joint_state(names, [9.9, u[k]], stamps[k], int(arrive[k]), None,
                                           k + 1)
            assert verdict is Verdict.ACCEPTED
            outs += o
            k += 1
        if step_on == 'timer':
            outs += st.on_tick(tick)
    ref = run_samples(ModelParams(), [(t - T0) * 1e-9 for t in stamps], u)
    idx = np.array([(o.t_ns - T0) // ModelParams().dt_ns for o in outs])
    scale = np.max(np.abs(ref['F_d']))
    np.testing.assert_allclose([o.F for o in outs], ref['F_d'][idx], rtol=1e-9,
                               atol=1e-9 * scale)
    if step_on == 'input':
        assert len(outs) == n  # one force per sample, at its time
        assert [o.t_ns for o in outs] == stamps


def test_stamps_and_sequence_numbers_beyond_int64_are_none_not_a_crash():
    """The rmw's 'no sequence number' (2^64 - 1) and a stamp beyond int64: timed without them."""
    none = LiveStepper(ModelParams(), NodeSettings(input_stamp='clock', step_on='input'))
    odd = LiveStepper(ModelParams(), NodeSettings(input_stamp='clock', step_on='input'))
    for k in range(40):
        u, t = 1e-3 * math.sin(k / 10), T0 + k * MS
        assert none.on_message(u, t, None, None) == odd.on_message(u, t, 1 << 70, 2**64 - 1)
    assert odd.counters.accepted == 40 and odd.times.state() == none.times.state()
    settings = NodeSettings(input_type='joint_state', input_stamp='header')
    header = LiveStepper(ModelParams(), settings)
    assert header.on_joint_state(['d'], [0.1], 1 << 64, T0)[0] is Verdict.NO_STAMP
    assert header.counters.rejected_message == 1


def test_joint_states_without_the_joint_mismatched_or_unstamped_are_rejected_and_counted():
    st = LiveStepper(ModelParams(), NodeSettings(input_type='joint_state', joint_name='damper'))
    assert st.on_joint_state(['wheel'], [0.1], T0, T0)[0] is Verdict.NO_JOINT
    assert st.on_joint_state(['damper', 'wheel'], [0.1], T0, T0)[0] is Verdict.MISMATCH
    assert st.on_joint_state(['damper'], [0.1], 0, T0)[0] is Verdict.NO_STAMP
    assert st.on_joint_state(['wheel', 'damper'], [0.3, 0.1], T0, T0)[0] is Verdict.ACCEPTED
    assert st.latest == (T0, 0.1)  # the damper's entry, at its stamp
    c = st.counters
    assert c.rejected_message == 3 and c.accepted == 1 and c.received == 4
    assert st.health(T0, c).level == WARN  # rejections are reported
    # the joint twice: which entry is the damper's cannot be told, so neither is taken
    twice = LiveStepper(ModelParams(), NodeSettings(input_type='joint_state', joint_name='damper'))
    assert twice.on_joint_state(['damper', 'wheel', 'damper'], [0.1, 0.0, 0.2], T0, T0)[0] \
        is Verdict.DUPLICATE_JOINT
    assert twice.counters.rejected_message == 1 and twice.latest is None
    # a new layout is searched again (and a duplicate found in it)
    assert twice.on_joint_state(['damper', 'wheel'], [0.1, 0.0], T0, T0)[0] is Verdict.ACCEPTED
    assert twice.on_joint_state(['wheel', 'damper', 'damper'], [0.0, 0.1, 0.2], T0 + MS, T0)[0] \
        is Verdict.DUPLICATE_JOINT
    # without joint_name: the message's only entry, and nothing else
    only = LiveStepper(ModelParams(), NodeSettings(input_type='joint_state'))
    assert only.on_joint_state(['any'], [0.2], T0, T0)[0] is Verdict.ACCEPTED
    assert only.on_joint_state(['a', 'b'], [0.2, 0.3], T0 + MS, T0)[0] is Verdict.NO_JOINT


class _CountingNames(list):
    """A JointState ``name`` list that counts how many entries are read."""

    reads = 0

    def __getitem__(self, i):
        _CountingNames.reads += 1
        return super().__getitem__(i)

    def __iter__(self):
        for i in range(len(self)):
            yield self[i]


def test_a_10k_joint_message_costs_one_lookup_after_its_layout_is_known():
    """The joint's index is kept per layout: the first message is searched, the rest read once."""
    names = _CountingNames(f'j{k}' for k in range(10_000))
    st = LiveStepper(ModelParams(), NodeSettings(input_type='joint_state', joint_name='j7777'))
    positions = np.zeros(10_000)
    _CountingNames.reads = 0
    assert st.on_joint_state(names, positions, T0, T0)[0] is Verdict.ACCEPTED
    first = _CountingNames.reads
    assert first >= 10_000  # searched in full: a duplicate would be found
    for k in range(1, 101):
        positions[7777] = 1e-5 * k
        assert st.on_joint_state(names, positions, T0 + k * MS, T0 + k * MS)[0] \
            is Verdict.ACCEPTED
    assert _CountingNames.reads - first == 100  # one comparison per message
    assert st.latest == (T0 + 100 * MS, 1e-3)


def test_sequence_gaps_are_counted_for_the_owner_and_reported():
    from damper_ros.core.stamps import WriterStreams  # noqa: PLC0415

    ws = WriterStreams()
    lost = [ws.take(k, T0 + k * MS, T0 + k * MS, 1e8)[1] for k in (1, 2, 3, 6, 7)]
    assert lost == [0, 0, 0, 2, 0] and ws.lost == 2  # 4 and 5 lost
    # a second writer starts at 1: its numbers continue its own sequence, it owns nothing
    for k in (1, 2, 3):
        writer, _ = ws.take(k, T0 + (7 + k) * MS + 300_000, T0 + (7 + k) * MS, 1e8)
        assert writer is not ws.owner
    assert ws.take(8, T0 + 8 * MS, T0 + 8 * MS, 1e8) == (ws.owner, 0) and ws.foreign == 3
    # through the stepper: lost samples make the period WARN
    st = LiveStepper(ModelParams(), NodeSettings(input_stamp='source'))
    mark = st.counters.copy()
    for k in range(1, 200):
        if k not in (50, 51, 52):
            st.on_message(0.001 * k, T0 + k * MS + 50_000, T0 + k * MS, k)
    period = st.counters.minus(mark)
    assert period.samples_lost == 3
    h = st.health(T0 + 200 * MS, period)
    assert h.level == WARN and any('3 samples lost' in m for m in h.messages)


def test_clock_input_answers_the_first_sample_with_the_fourth_and_times_all_on_the_clock():
    """input_stamp clock: 5 % of the samples published up to 2 ms late; no knot is lost."""
    rng = np.random.default_rng(9)
    n = 400
    true = T0 + np.arange(n) * MS
    src = true + rng.uniform(0, 20_000, n).astype(np.int64)
    late = rng.random(n) < 0.05
    src[late] += rng.uniform(0, 2 * MS, late.sum()).astype(np.int64)
    src = np.maximum.accumulate(src)  # published in order
    st = LiveStepper(ModelParams(), NodeSettings(step_on='input'))
    u = case_samples(2, n)
    outs = []
    for k in range(n):
        got = st.on_message(u[k], int(src[k]) + 30_000, int(src[k]), k + 1)[1]
        # the first sample's force waits for the young clock's FIRST_LEAST samples (3 ms)
        assert len(got) == (1 if k == stamps.FIRST_LEAST - 1 else 0) or k >= stamps.FIRST_LEAST
        outs += got
    c = st.counters
    assert c.samples_held > 0 and c.accepted == n == len(outs)
    assert st.times.state().state == 'locked'
    # each time is the true instant plus the writer's least delay (under 20 us: its stamps
    # are the node's clock, so the receipts' 30 us are not added), within a step; the young
    # clock's first sample went out before its line, at its own stamp
    t = np.array([o.t_ns for o in outs])
    dt = ModelParams().dt_ns
    assert np.all(np.abs(t[1:] - true[1:]) <= 20_000 + dt)
    assert np.max(src - true) > MS  # what the stamps alone would have given


@pytest.mark.parametrize('step_on', ['timer', 'input'])
@pytest.mark.parametrize('rate, late_us, first_error', [(1000.0, 600, 0.005), (100.0, 900, 0.02)],
                         ids=['1 kHz, 0.6 ms', '100 Hz, 0.9 ms'])
def test_a_late_first_stamp_gets_the_models_force_just_after_the_first_sample(
        step_on, rate, late_us, first_error):
    """
    The first stamp published late (a cold first publish call, a loaded rig), the rest on time.

    The model starts at rest at the first sample, and the offline force jumps to the main
    piston's at the first segment's velocity right after it: a force at rest labelled at the
    late stamp was 13.8 % of the offline max|F| off over DDS at 100 Hz.  The first force waits
    for the samples after it (``FIRST_WAIT_NS``) and is the model's just after the first
    sample: every force within the HIL gates, the first one too, within one period + 20 ms.
    At rest it would be 13.8 % off at 100 Hz and 1.5 % at 1 kHz; at 100 Hz the velocity
    comes from the first two stamps, 0.9 ms short of the period: 1.4 %.
    """
    period, n = int(1e9 / rate), int(rate)  # one second
    true = T0 + np.arange(n) * period
    src = true + 15_000
    src[0] += late_us * 1000
    u = case_samples(2, n, 1.0 / rate)
    st = LiveStepper(ModelParams(), NodeSettings(step_on=step_on))
    outs = []  # (model time, F, when)
    k, now = 0, T0
    while now < true[-1] + 50 * MS:  # 1 kHz ticks (timer), polls (input), the samples between
        while k < n and src[k] + 40_000 <= now:
            got = st.on_message(u[k], int(src[k]) + 40_000, int(src[k]), k + 1, now_ns=now)[1]
            outs += [(o.t_ns, o.F, now) for o in got]
            k += 1
        if step_on == 'timer':
            outs += [(o.t_ns, o.F, now) for o in st.on_tick(now)]
        else:
            outs += [(o.t_ns, o.F, now) for o in st.poll(now)]
        now += MS
    t, F, when = (np.array(x) for x in zip(*outs))
    ref = run_samples(ModelParams(), (true - T0) * 1e-9, u)
    scale = np.abs(ref['F_d']).max()
    keep = t <= true[-1]
    err = force_error(ref['t'], ref['F_d'], (t[keep] - T0) * 1e-9, F[keep], 1e-4) / scale
    assert err.max() <= 0.05 and np.percentile(err, 99.9) <= 0.02, err.max()
    assert err[0] <= first_error, err[0]
    assert F[0] != 0.0  # the main piston moves
    assert when[0] - src[0] <= period + 20 * MS


@pytest.mark.parametrize('step_on', ['timer', 'input'])
def test_a_writer_frozen_in_its_first_publish_gets_the_first_force_from_its_catch_up(step_on):
    """
    A 100 Hz rig frozen 97 ms inside its first publish: the first force from its catch-up run.

    Captured over DDS: its first sample
    stamped 0.23 ms late but delivered with the backlog, samples 2-10 stamped as it caught up
    (50 us apart), the rest on time.  The first two stamps span the freeze (97.9 ms: the first
    force nearly at rest, 12.4 % of the offline max|F|); the answer waits while the samples
    come as a catch-up run and takes the least span a step since the first (the run's end:
    the period), and the first force is the model's just after the first sample.
    """
    period, n = 10 * MS, 100
    true = T0 + np.arange(n) * period
    src = true + 15_000
    src[0] = true[0] + 230_000
    src[1:10] = true[0] + 97_100_000 + np.arange(9) * 50_000  # the backlog, as published
    rec = np.maximum(src + 40_000, true[0] + 97_140_000)  # the first arrives with the backlog
    u = case_samples(2, n, 0.01)
    st = LiveStepper(ModelParams(), NodeSettings(step_on=step_on))
    outs, k, now = [], 0, T0
    while now < true[-1] + 50 * MS:
        while k < n and rec[k] <= now:
            got = st.on_message(u[k], int(rec[k]), int(src[k]), k + 1, now_ns=now)[1]
            outs += [(o.t_ns, o.F, now) for o in got]
            k += 1
        step = st.on_tick(now) if step_on == 'timer' else st.poll(now)
        outs += [(o.t_ns, o.F, now) for o in step]
        now += MS
    t, F, when = (np.array(x) for x in zip(*outs))
    ref = run_samples(ModelParams(), (true - T0) * 1e-9, u)
    scale = np.abs(ref['F_d']).max()
    err = force_error(ref['t'], ref['F_d'], (t[:1] - T0) * 1e-9, F[:1], 1e-4) / scale
    assert t[0] == src[0] and err[0] <= 0.02, err[0]  # at its stamp: 12.4 % from the freeze
    assert rec[10] <= when[0] <= rec[0] + FIRST_WAIT_NS  # after the run's end, within the wait


@pytest.mark.parametrize('step_on', ['timer', 'input'])
def test_a_single_sample_is_answered_at_rest_after_the_wait(step_on):
    """`ros2 topic pub --once`: no second sample comes; the force at rest after FIRST_WAIT_NS."""
    st = LiveStepper(ModelParams(), NodeSettings(step_on=step_on))
    assert st.on_message(0.01, T0 + 40_000, T0, 1)[1] == []
    answer = st.on_tick if step_on == 'timer' else st.poll
    assert answer(T0 + 40_000 + FIRST_WAIT_NS) == []  # it still waits
    outs = answer(T0 + 40_000 + FIRST_WAIT_NS + MS)
    assert [(o.t_ns, o.F) for o in outs] == [(T0, 0.0)]  # its own stamp, the model at rest
    later = answer(T0 + 40_000 + FIRST_WAIT_NS + 2 * MS)
    assert later == [] and st.counters.published == 1


def test_a_late_tick_publishes_the_periods_it_missed_and_a_stall_restarts_the_grid():
    st = LiveStepper(ModelParams(), NodeSettings(input_stamp='receipt'))
    ticks = [T0 + k * MS + 100_000 for k in range(10)]
    outs = []
    for k, t in enumerate(ticks):
        st.on_sample(t - 50_000, 0.0)
        outs.append(st.on_tick(t))
    assert all(len(o) == 1 for o in outs)
    st.on_sample(T0 + 12 * MS + 250_000, 0.0)
    late = st.on_tick(T0 + 12 * MS + 300_000)  # the timer skipped the periods at 10 and 11 ms
    assert len(late) == 3 and st.counters.ticks_caught_up == 2
    assert [o.t_ns for o in late] == sorted({o.t_ns for o in late})  # spread over the stretch
    nxt = st.on_tick(T0 + 13 * MS + 100_000)  # on time again
    assert len(nxt) == 1
    stall = st.on_tick(T0 + 60 * MS + 100_000)  # a 47 ms stall: beyond TICK_CATCHUP periods
    assert len(stall) == 1 and st.counters.ticks_skipped == 46
    published = st.counters.published
    assert published == sum(map(len, outs)) + len(late) + len(nxt) + len(stall)
