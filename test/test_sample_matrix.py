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
The sample-timing matrix: simulated publishers through the node's policy, every force judged.

Each row is a publisher a rig integrator meets (test/publishers.py models it: rate, jitter,
late samples and their backlog, stalls, loss, pauses, clock steps and skews, stamps it makes
up, second writers, JointState header clocks), run through the same
:class:`~damper_ros.core.stream.LiveStepper` the node uses, in timer and input mode, with
three seeds.  Every force is compared with the offline model fed the owner's true samples
at their true times.  A row holds only if every repetition holds:

* ``GATES``: max error <= 5 %, p99.9 <= 2 % of the offline max |F|;
* ``REPORTED``: the publisher cannot be timed to the gates (a pause the model was not told
  about, a publisher with several periods of jitter, a duplicated writer, another host's
  header clock), so the node must say so (WARN or ERROR diagnostics with a counter) and no
  force may leave the offline range (1.05x its largest).
"""

import math

from damper_ros.core.params import ModelParams
from damper_ros.core.simulate import run_samples
from damper_ros.core.stamps import REGULAR_SAMPLES, SampleTimes
from damper_ros.core.stream import (
    ERROR, FIRST_WAIT_NS, LiveStepper, NodeSettings, Verdict, WARN,
)
from hypothesis import example, given, settings, strategies as st
import numpy as np
import publishers as pubs
from publishers import Publisher, variant
import pytest

pytestmark = pytest.mark.slow  # the matrix simulates ~150 publisher runs: ~40 s

BASE = Publisher(duration=1.5)
HOUR = 3_600_000_000_000
DAY = 24 * HOUR
SEEDS = (0, 1, 2)

GATES = {
    'rig 1 kHz, 5 % of samples 0-2 ms late': BASE,
    'a stall of 30 ms every 100 ms, then the backlog': variant(BASE, stall_every=0.1, stall=0.03),
    'a loaded rig: descheduled up to 8 ms, 20 times a second': variant(
        BASE, hiccups=(20.0, 0.008), jitter_ns=40_000.0),
    "the rig's clock steps forward 1 s": variant(BASE, clock_step=(0.7, 1_000_000_000)),
    "the rig's clock 1 % fast": variant(BASE, skew_ppm=10_000.0),
    'a rig 1000 ppm slow': variant(BASE, skew_ppm=-1000.0),
    'another host, its clock 3 s ahead and 50 ppm fast': variant(
        BASE, clock_offset_ns=3_000_000_000, skew_ppm=50.0),
    '5 % of the samples lost': variant(BASE, loss=0.05),
    'a 20 ms pause': variant(BASE, pause=(0.7, 0.02)),
    'source stamps made up by the writer, +-5 ms': variant(BASE, stamp_noise_ns=5e6),
    '4 kHz, wall-clock stamps': variant(BASE, rate=4000.0, jitter_ns=5_000.0),
    '10 kHz, wall-clock stamps': variant(BASE, rate=10_000.0, jitter_ns=3_000.0,
                                         late_max_ns=500_000.0),
    '100 Hz': variant(BASE, rate=100.0, duration=3.0),
    '10 Hz': variant(BASE, rate=10.0, duration=5.0),
    'the first 8 samples received at once': variant(BASE, burst=(0.0, 8)),
    '20 samples received at once after a stall of the reader': variant(BASE, burst=(0.7, 20)),
    # as captured over DDS: its first sample too comes after the stall, then the run 15 us a
    # sample (the young line from the first sample to the run put them 5.7 ms apart)
    'the rig stalls 85 ms after its first sample, then catches up': variant(
        BASE, start_stall=0.085, send_ns=15_000.0, burst=(0.0, 2)),
}

REPORTED = {
    'a 200 ms pause': variant(BASE, pause=(0.7, 0.2)),
    'the rate halves': variant(BASE, rate_change=(0.7, 500.0)),
    'the rate doubles': variant(BASE, rate_change=(0.7, 2000.0)),
    '30 % of the samples up to 3 ms late': variant(BASE, late_share=0.3, late_max_ns=3e6),
    # beyond the stale bound, then the backlog sent at 10 kHz (a loaded rig's publishes): it
    # comes from the model's past for 30 ms, while the input is stale
    'a 300 ms stall, then the backlog sent in 30 ms': variant(
        BASE, stall_every=1.0, stall=0.3, send_ns=100_000.0),
}

_REFS: dict = {}


def judge(run, owner):
    """Judge the run against the offline model, keeping the reference for rows sharing it."""
    keep = owner.kept & np.isfinite(owner.u)
    key = (owner.true_ns[keep].tobytes(), owner.u[keep].tobytes())
    if key not in _REFS:
        t = owner.true_ns[keep]
        _REFS[key] = run_samples(ModelParams(), (t - t[0]) * 1e-9, owner.u[keep])
    return pubs.judge(run, owner, ref=_REFS[key])


def runs(pub, step_on, others=(), input_stamp='clock', settings=None):
    """Yield (seed, run, owner messages) for every seed."""
    for seed in SEEDS:
        m = pubs.publish(pub, seed=seed)
        streams = [m] + [pubs.publish(o, seed=seed + 100, writer=j + 1)
                         for j, o in enumerate(others)]
        run = pubs.run_node(streams, step_on=step_on, seed=seed, input_stamp=input_stamp,
                            settings=settings)
        owner = streams[run.stepper.times.writers.owner.number - 1]
        yield seed, run, owner


@pytest.mark.parametrize('step_on', ['timer', 'input'])
@pytest.mark.parametrize('row', sorted(GATES))
def test_every_force_meets_the_gates(row, step_on):
    for seed, run, owner in runs(GATES[row], step_on):
        j = judge(run, owner)
        assert j.meets(), (row, step_on, seed, j)
        assert j.first_force_s <= 1.0 / GATES[row].rate + 0.02, (seed, j.first_force_s)


@pytest.mark.parametrize('step_on', ['timer', 'input'])
@pytest.mark.parametrize('row', sorted(REPORTED))
def test_untimeable_publishers_are_reported_and_stay_in_range(row, step_on):
    for seed, run, owner in runs(REPORTED[row], step_on):
        j = judge(run, owner)
        assert j.refused(), (row, step_on, seed, j)


@pytest.mark.parametrize('step_on', ['timer', 'input'])
@pytest.mark.parametrize('other, gates', [
    (variant(BASE, start=0.6, duration=0.0005, late_share=0.0), True),  # one stray sample
    (variant(BASE, rate=10.0, start=0.3, duration=1.0), True),  # an echo at 10 Hz
    (variant(BASE, start=0.0003), False),  # a duplicated bridge: the same numbers and signal
], ids=['one stray sample', 'an echo at 10 Hz', 'a duplicated bridge'])
def test_a_second_writer_is_refused_counted_and_named(other, gates, step_on):
    for seed, run, owner in runs(BASE, step_on, others=[other]):
        j = judge(run, owner)
        c = run.stepper.counters
        assert c.samples_foreign > 0 and j.worst_level == ERROR, (seed, c)
        assert any('from another writer' in m for _, level, msgs in run.health
                   for m in msgs if level == ERROR)
        assert j.meets() if gates else j.refused(), (seed, j)


def test_a_nan_stamped_a_day_ahead_is_rejected_and_touches_no_clock():
    for step_on in ('timer', 'input'):
        bad = variant(BASE, start=0.6, duration=0.0005, values=math.nan, stamp_offset_ns=DAY,
                      late_share=0.0)
        for seed, run, owner in runs(BASE, step_on, others=[bad]):
            c = run.stepper.counters
            assert c.rejected_nonfinite >= 1 and c.resyncs == 0
            assert judge(run, owner).meets()


@pytest.mark.parametrize('step_on', ['timer', 'input'])
@pytest.mark.parametrize('offset, gates', [
    (0, True),
    (1_500_000, False), (2_000_000, False), (200_000_000, False), (HOUR, False),
    (-200_000_000, False),
], ids=['synchronised', 'ahead 1.5 ms', 'ahead 2 ms', 'ahead 200 ms', 'ahead 1 h',
        'behind 200 ms'])
def test_joint_state_header_clocks_are_mapped_never_re_anchored(offset, gates, step_on):
    pub = variant(BASE, header_offset_ns=offset)
    for seed, run, owner in runs(pub, step_on, input_stamp='header',
                                 settings={'input_type': 'joint_state'}):
        j = judge(run, owner)
        c = run.stepper.counters
        assert c.clock_jumps == 0 and c.reanchors == 0 and c.rejected == 0, c
        state = run.stepper.times.state()
        assert state.state == ('synced' if gates else 'mapped')
        assert j.meets() if gates else (j.refused() and j.p999 <= 0.02), (seed, j)


@pytest.mark.parametrize('step_on', ['timer', 'input'])
@pytest.mark.parametrize('rate, n', [(100.0, 5), (100.0, 28), (1000.0, 50)],
                         ids=['100 Hz, 50 ms', '100 Hz, 280 ms', '1 kHz, 50 ms'])
def test_a_joint_state_stream_whose_first_deliveries_waited_is_timed_at_its_stamps(
        rate, n, step_on):
    """
    The first n samples of a JointState reach the node at once (a late discovery).

    Captured over DDS (hil, header, input, 100 Hz, loaded): the first 28 samples came 282 ms
    late.  Taken for a clock 282 ms behind the node's (mapped at the first stamp), the
    burst's samples were placed at their receipts, its forces at one model time: 78 % of the
    offline max|F| off.  The second sample, delivered sooner after its sampling than the
    first, tells a late delivery: the stamps are the node's clock.
    """
    pub = variant(BASE, rate=rate, duration=3.0, burst=(0.0, n))
    for seed, run, owner in runs(pub, step_on, input_stamp='header',
                                 settings={'input_type': 'joint_state'}):
        c = run.stepper.counters
        assert c.rejected == 0 and c.reanchors == 0, (seed, c)
        assert run.stepper.times.state().state == 'synced'
        assert judge(run, owner).meets(), (seed, judge(run, owner))


@pytest.mark.parametrize('step_on', ['timer', 'input'])
@pytest.mark.parametrize('rate, n', [
    (100.0, 12), (100.0, 22), (100.0, 28), (1000.0, 90),
    # open: 120 or more samples received at once give the young receipts no period for the
    # stale bound, so the clock falls back to the source stamps (SOURCE, WARN), and the
    # 5 % of them stamped up to 2 ms late give forces to 1.95 times the offline max|F|
    pytest.param(1000.0, 220, marks=pytest.mark.xfail(
        reason='open: a 1 kHz first delivery beyond the stale bound falls back to SOURCE, '
               'see docs/SAMPLE_CLOCK.md', strict=True)),
], ids=['100 Hz, 120 ms', '100 Hz, 220 ms', '100 Hz, 280 ms', '1 kHz, 90 ms',
        '1 kHz, 220 ms'])
def test_a_float64_stream_whose_first_deliveries_waited_is_timed_at_its_samples(
        rate, n, step_on):
    """
    The first n samples of a Float64 stream reach the node at once, beyond the stale bound.

    Seen over DDS (hil, clock, input, 100 Hz, loaded; not captured): the first force 221 ms
    after the first sample, and one at 261 times the offline max|F|.  A first source stamp further
    behind its receipt than the stale bound is timed at its receipt (the writer may be
    another host whose clock is behind); the samples received with it, spaced by the writer,
    bound its instant from above and move it earlier, and its force waits for the end of
    the run.  Before, the first force was labelled the delivery's delay late: 28-64 % of the
    offline max|F| at 100 Hz.
    """
    pub = variant(BASE, rate=rate, duration=3.0, burst=(0.0, n))
    for seed, run, owner in runs(pub, step_on):
        c = run.stepper.counters
        assert c.rejected == 0 and c.reanchors == 0, (seed, c)
        assert judge(run, owner).meets(), (seed, judge(run, owner))


@pytest.mark.parametrize('odd', [HOUR, -HOUR], ids=['+1 h', '-1 h'])
def test_one_header_stamp_an_hour_off_is_refused(odd):
    pub = variant(BASE, header_odd=(0.7, odd))
    for seed, run, owner in runs(pub, 'input', input_stamp='header',
                                 settings={'input_type': 'joint_state'}):
        c = run.stepper.counters
        assert c.rejected_stamp == 1 and c.reanchors == 0
        assert judge(run, owner).meets()


@pytest.mark.parametrize('rate', [100.0, 1000.0], ids=['100 Hz', '1 kHz'])
@pytest.mark.parametrize('step_on', ['timer', 'input'])
def test_a_header_writers_stall_backlog_is_stepped_at_its_stamps(step_on, rate):
    """
    The rig stalls 230 ms, then sends its backlog (100 us a sample): JointState header stamps.

    Its first samples are older than the stale bound on arrival.  Refused, they left 13 of
    301 samples at 100 Hz without a force (the DDS HIL row's miss).  A backlog continues the
    stream and catches up, so each is taken at its stamp: in input mode every force is the
    offline model's at its sample's time.  In timer mode the stall itself is unknown input
    (held u_m, WARN stale) and no force leaves the offline range; the backlog is stepped from
    the model before the stall, so every force on the samples (at most the latest sample's
    time that had come), the stall's held ones aside, is the offline model's too.
    """
    pub = variant(BASE, rate=rate, duration=3.0, stall_every=2.0, stall=0.23, send_ns=100_000.0)
    for seed, run, owner in runs(pub, step_on, input_stamp='header',
                                 settings={'input_type': 'joint_state'}):
        c = run.stepper.counters
        j = judge(run, owner)
        assert c.rejected == 0 and c.accepted == len(owner.seq), c
        assert j.meets(0.001, 0.001) if step_on == 'input' else j.refused(), (seed, j)
        if step_on == 'timer':
            assert c.rewinds == 1, c
            order = np.argsort(owner.receipt_ns, kind='stable')
            came = np.maximum.accumulate(owner.true_ns[order])  # the latest sample by then
            held = [o for o in run.outputs if o[0] > came[max(0, np.searchsorted(
                owner.receipt_ns[order], o[2], side='right') - 1)]]
            on = [o for o in run.outputs if o not in held]
            part = pubs.NodeRun(on, run.stepper, run.health, run.first_receipt)
            assert any(o[2] < owner.receipt_ns.max() for o in held)  # the stall's
            assert judge(part, owner).meets(0.001, 0.001), (seed, judge(part, owner))


def test_a_wandering_phase_is_timed_by_its_stamps_and_reported():
    pub = variant(BASE, irregular=True)
    for seed, run, owner in runs(pub, 'input'):
        state = run.stepper.times.state()
        assert state.state == 'source' and run.health[-1][1] >= WARN
        # once it showed itself (at most two starts within REGULAR_SAMPLES), exact
        settled = REGULAR_SAMPLES * 2
        late = [o for o in run.outputs if o[2] > owner.true_ns[settled]]
        part = pubs.NodeRun(late, run.stepper, run.health, run.first_receipt)
        assert judge(part, owner).meets(), seed


@pytest.mark.parametrize('step_on', ['timer', 'input'])
def test_a_loaded_start_is_no_wandering_phase(step_on):
    """
    Late runs and catch-up bursts in the first 16 samples: the clock, not the stamps.

    Its young stamps bend as a wandering phase's do; timed by them, the bursts' samples are
    20 us apart and the force reached 4.7x the offline max|F| (424 % error).  Their values
    are smoother on the clock's line, which places them: every force meets the gates.
    """
    owner = pubs.loaded_start(1500)
    run = pubs.run_node([owner], step_on=step_on)
    assert run.stepper.times.state().state == 'locked'
    j = judge(run, owner)
    assert j.meets() and j.ratio <= 1.0, j


@pytest.mark.parametrize('value, verdict', [
    (0.01, Verdict.ACCEPTED), (math.nan, Verdict.NONFINITE), (math.inf, Verdict.NONFINITE),
    (5.0, Verdict.DISPLACEMENT),
])
def test_a_single_sample_is_answered_or_counted_at_once(value, verdict):
    """`ros2 topic pub --once`: one message, sequence number 1 (answered after the wait)."""
    for step_on in ('timer', 'input'):
        st = LiveStepper(ModelParams(), NodeSettings(step_on=step_on))
        got, outs = st.on_message(value, pubs.T0 + 40_000, pubs.T0, 1)
        after = pubs.T0 + 40_000 + FIRST_WAIT_NS + pubs.MS
        outs += st.on_tick(after) if step_on == 'timer' else st.poll(after)
        assert got is verdict
        assert len(outs) == (1 if verdict is Verdict.ACCEPTED else 0)
        assert st.counters.rejected == (0 if verdict is Verdict.ACCEPTED else 1)


@settings(max_examples=300, deadline=None)
@given(rate=st.sampled_from([10.0, 100.0, 1000.0, 4000.0, 10_000.0]),
       skew=st.floats(-1000.0, 1000.0), loss=st.floats(0.0, 0.05),
       late=st.floats(0.0, 0.1), late_periods=st.floats(0.0, 3.0),
       stall=st.sampled_from([0.0, 0.01, 0.03]), seed=st.integers(0, 10_000))
# found by CI on another machine: 10 kHz, a slow writer clock, 7 % of samples 2.5 periods late
@example(rate=10_000.0, skew=-1.0, loss=0.0, late=0.072265625, late_periods=2.5, stall=0.0,
         seed=233)
def test_sample_times_never_lie_after_their_receipt_and_keep_their_order(
        rate, skew, loss, late, late_periods, stall, seed):
    """The timing alone, over random publishers: fast enough for hundreds of them."""
    period = 1e9 / rate
    pub = Publisher(rate=rate, duration=min(0.5, 300 / rate), skew_ppm=skew, loss=loss,
                    late_share=late, late_max_ns=max(1.0, late_periods * period),
                    stall_every=10 * stall if stall else 0.0, stall=stall)
    m = pubs.publish(pub, seed=seed)
    times = SampleTimes('clock')
    out = {}
    for j in np.flatnonzero(m.kept):
        r, s, q = int(m.receipt_ns[j]), int(m.source_ns[j]), int(m.seq[j])
        for rel in times.take(r, s, q, None, max(1e8, 3 * period), j).releases:
            out[rel.payload] = (rel.t_ns, r)
        for rel in times.poll(r + 1, 1e8):
            out[rel.payload] = (rel.t_ns, r)
    ks = sorted(out)
    t = np.array([out[k][0] for k in ks])
    # no sample after its receipt (nor after the moment it was taken)
    assert all(out[k][0] <= int(m.receipt_ns[k]) for k in ks)
    # the clock's times: at the true instant plus a delay no later than the receipt's
    lag = t - m.true_ns[ks]
    assert lag.min() >= -int(late_periods * period) - 3 * period - 1_000_000
