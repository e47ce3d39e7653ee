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
Sample times (damper_ros.core.stamps): the hull's invariants and each policy's states.

The whole-stream behaviour against the offline model is test_sample_matrix.py; here each
piece is checked on its own: the lower hull and its line (the invariants the estimator
rests on), the writers on an input, the stamp map, and the clock's transitions.
"""

import math
import os

from damper_ros.core.cases import CASES
from damper_ros.core.stamps import (
    ClockTiming,
    FIRST_SAMPLES,
    Line,
    LINK_DELAY_NS,
    LowerHull,
    python_line_value,
    PythonHull,
    REMAP_AGREEING,
    SAME_CLOCK_NS,
    SampleTimes,
    StampTiming,
    TRANSPORT_NS,
    WriterStreams,
)
from hypothesis import given, strategies as st
import numpy as np
import publishers as pubs
import pytest

#: The hulls: the compiled one (_hull.c) where it is built, and its Python reference.
HULLS = [PythonHull] + ([LowerHull] if LowerHull is not PythonHull else [])
#: Where a C compiler is (test/conftest.py), the compiled hull must be built: its tests then
#: fail rather than skip; DAMPER_ROS_BACKEND=python chooses the reference on purpose.
NO_COMPILED_HULL = pytest.mark.skipif(
    LowerHull is PythonHull and (os.environ.get('DAMPER_ROS_REQUIRE_KERNEL') != '1'
                                 or os.environ.get('DAMPER_ROS_BACKEND') == 'python'),
    reason='the compiled hull (_hull.c) is not built or not chosen')
T0 = 1_797_000_000_000_000_000  # a wall-clock epoch, ns: beyond what a float holds exactly
P = 1_000_000  # 1 kHz


def brute_lp_line(xs, ys):
    """Return the linear-programming line by brute force: every pair's line under all."""
    mid = (xs[0] + xs[-1]) / 2
    best = None
    for i in range(len(xs)):
        for j in range(i + 1, len(xs)):
            b = (ys[j] - ys[i]) / (xs[j] - xs[i])
            a = ys[i] - b * xs[i]
            if all(y >= a + b * x - 1e-6 for x, y in zip(xs, ys)):
                value = a + b * mid
                if best is None or value > best[0] + 1e-9:
                    best = (value, a, b)
    return best


@pytest.mark.parametrize('hull', HULLS)
@given(st.lists(st.integers(0, 50_000), min_size=3, max_size=40))
def test_the_hull_line_is_the_lp_line_and_lies_under_every_point(hull, delays):
    """The line maximises its height at the mean abscissa among lines under all points."""
    xs = list(range(len(delays)))
    ys = [T0 + k * P + d for k, d in zip(xs, delays)]
    h = hull()
    for x, y in zip(xs, ys):
        h.add(x, y)
    line = h.line()
    assert all(y >= line.value(x) for x, y in zip(xs, ys))
    best = brute_lp_line(xs, [y - T0 for y in ys])
    mid = (xs[0] + xs[-1]) // 2
    assert line.value(mid) - T0 == pytest.approx(best[1] + best[2] * mid, abs=1.0)


@pytest.mark.parametrize('hull', HULLS)
def test_a_mean_on_a_vertex_takes_the_mean_slope_of_its_edges(hull):
    """Five points, the middle one a vertex: any slope between its edges is optimal; the mean."""
    delays = [89_000, 65_000, 45_000, 108_000, 820_000]  # a young 100 Hz clock, the last late
    h = hull()
    for k, d in enumerate(delays):
        h.add(k, T0 + k * P + d)
    line = h.line()
    assert line.value(2) == T0 + 2 * P + 45_000  # through the vertex at the mean
    left, right = (45_000 - 65_000), (108_000 - 45_000)  # its edges: -20 and +63 us a period
    assert line.value(4) - (T0 + 4 * P) == 45_000 + (left + right)  # twice the mean slope
    assert all(T0 + k * P + d >= line.value(k) for k, d in enumerate(delays))


@pytest.mark.parametrize('hull', HULLS)
@given(st.lists(st.integers(0, 30_000), min_size=8, max_size=60),
       st.integers(P, 50 * P))
def test_a_point_above_the_line_leaves_the_line_left_of_it(hull, delays, lateness):
    """Late samples cannot move the fit: a point above the line changes no vertex left of it."""
    h = hull()
    for k, d in enumerate(delays):
        h.add(k, T0 + k * P + d)
    line = h.line()
    k = len(delays)
    before = h.vertices()[:-1]
    h.add(k, line.value(k) + lateness)  # above the line
    assert h.vertices()[:len(before)] == before


@pytest.mark.parametrize('hull', HULLS)
def test_the_hull_keeps_a_window_and_bounded_memory(hull):
    """Drifting rate (a convex envelope: every point a vertex) and 1e5 points: bounded."""
    h = hull(window=10 * P, max_vertices=64)
    for k in range(100_000):
        h.add(k, T0 + k * P + 10 * k * k)  # strictly convex: every point is a vertex
        assert len(h) <= 64
    # the window: the first vertex is the last one older than 10 ms (it covers the window)
    (_, y0), (_, y1) = h.vertices()[:2]
    assert 10 * P <= h.last[1] - y0 <= 10 * P + (y1 - y0)
    big = hull(max_vertices=64)
    for k in range(100_000):
        big.add(k, T0 + k * P + 10 * k * k)
        assert len(big) <= 64  # the cap, when the window holds more


@pytest.mark.parametrize('hull', HULLS)
def test_integer_times_stay_exact_at_any_epoch(hull):
    """Stamps near 2^62 ns: the line's value is exact integer arithmetic (no float rounding)."""
    big = 1 << 62
    h = hull()
    for k in range(1000):
        h.add(k, big + k * 100_000 + (k % 7) * 3)  # a 10 kHz clock
    line = h.line()
    assert line.value(2000) == big + 2000 * 100_000
    assert isinstance(line.value(5), int)


@NO_COMPILED_HULL
@given(st.lists(st.tuples(st.integers(1, 1 << 40), st.integers(-(1 << 40), 1 << 40),
                          st.booleans()), min_size=1, max_size=120),
       st.sampled_from([0, T0, (1 << 62) + 12_345, -(1 << 62)]),
       st.sampled_from([(10 ** 10, 512), (50 * P, 5), (1 << 62, 2), (3 * P, 64)]),
       st.sampled_from([(1, 1), (P, 1), (-7, 3), (1 << 80, 3), (-(1 << 70), 1 << 65)]))
def test_the_compiled_hull_is_the_python_hull(steps, epoch, shape, slope):
    """_hull.c against its Python reference: the same vertices, lines and integers, any size."""
    assert LowerHull is not PythonHull  # a compiler is here: it must have been built
    ref, fast = PythonHull(*shape), LowerHull(*shape)
    x = 0
    for dx, dy, probe in steps:
        x += dx
        y = epoch + x * 1000 + dy
        for h in (ref, fast):
            h.add(x, y)
        assert fast.vertices() == ref.vertices()
        assert (fast.points, len(fast), fast.span, fast.last) == (
            ref.points, len(ref), ref.span, ref.last)
        line = ref.line()
        assert fast.line() == line and type(fast.line()) is type(line)
        assert fast.support(*slope) == ref.support(*slope)
        if probe and len(ref) >= 2:
            at = x - dx // 2
            assert fast.edge_at(at) == ref.edge_at(at)
            assert fast.bend(line) == ref.bend(line)
    with pytest.raises(ValueError):
        fast.add(x, 0)  # not after the newest point, as the reference refuses


@NO_COMPILED_HULL
@given(st.integers(-(1 << 70), 1 << 70), st.integers(-(1 << 70), 1 << 70),
       st.integers(-(1 << 70), 1 << 70), st.integers(1, 1 << 70), st.integers(-(1 << 70), 1 << 70))
def test_the_compiled_line_value_is_the_python_one(x0, y0, num, den, x):
    """Line.value compiled: the reference's rounding (half up) in 128 bits or Python integers."""
    assert Line.value is not python_line_value
    for line in (Line(x0, y0, num, den), Line(x0 >> 10, y0 >> 10, num >> 12, den >> 12 or 1),
                 Line(x0, y0, num, -den)):
        for at in (x, x >> 10, line.x0 + 1):
            assert line.value(at) == python_line_value(line, at)
            assert type(line.value(at)) is int


@NO_COMPILED_HULL
def test_a_hull_point_outside_int64_is_refused_by_the_compiled_hull():
    """int64 is the rmw's type for stamps and sequence numbers; beyond it, a clear error."""
    assert LowerHull is not PythonHull
    h = LowerHull()
    with pytest.raises(OverflowError, match='int64'):
        h.add(1 << 63, 0)
    assert len(h) == 0


def test_writers_are_told_apart_and_the_first_owns_the_input():
    ws = WriterStreams()
    t = lambda k: T0 + k * P  # noqa: E731
    for k in range(1, 100):
        w, lost = ws.take(k, t(k), t(k) + 40_000, 1e8)
        assert w is ws.owner and lost == 0
    # a second writer numbered from 1, a little later than the owner: never the owner's
    for k in range(1, 50):
        w, _ = ws.take(k, t(k) + 300_000, t(k) + 340_000, 1e8)
        assert w is not ws.owner
    assert ws.foreign == 49 and ws.handovers == 0
    # two writers numbered alike (a duplicated bridge): the stamps tell them apart
    a, b = ws.take(100, t(100), t(100) + 40_000, 1e8)[0], ws.take(50, t(50) + 300_000, 0, 1e8)[0]
    assert a is ws.owner and b is not ws.owner
    # the owner falls silent: after the timeout the next writer owns the input
    w, _ = ws.take(51, t(200), t(200), 0.05e9)
    assert w is ws.owner and ws.handovers == 1


def test_the_source_stamps_of_another_host_are_mapped_and_no_time_is_in_the_future():
    """A header or source clock 3 s ahead, 50 ppm fast: mapped, each time before its receipt."""
    rng = np.random.default_rng(5)
    timing = StampTiming('source')
    out = []
    for k in range(3000):
        true = T0 + k * P
        stamp = int(3_000_000_000 + true * (1 + 50e-6)) - int(T0 * 50e-6)
        receipt = true + 50_000 + int(rng.exponential(20_000))
        rel = timing.take(stamp, receipt, 1e8, k).releases[0]
        out.append((rel.t_ns, receipt, true))
    assert timing.state == 'mapped'
    t, r, true = (np.array(x) for x in zip(*out))
    assert np.all(t <= r)
    assert np.abs(t[1000:] - true[1000:] - 50_000).max() <= 20_000


def test_stamps_of_the_node_clock_are_used_as_they_are():
    timing = StampTiming('header')
    for k in range(10):
        rel = timing.take(T0 + k * P, T0 + k * P + 80_000, 1e8, k).releases[0]
        assert rel.t_ns == T0 + k * P
    assert timing.state == 'synced'


def test_a_wild_stamp_is_refused_and_agreeing_ones_are_a_step():
    timing = StampTiming('header')
    for k in range(100):
        timing.take(T0 + k * P, T0 + k * P + 80_000, 1e8, k)
    hour = 3_600_000_000_000
    assert timing.take(T0 + 100 * P + hour, T0 + 100 * P + 80_000, 1e8, 100).code == 'stamp'
    assert timing.take(T0 + 101 * P - hour, T0 + 101 * P + 80_000, 1e8, 101).code == 'stamp'
    assert timing.take(T0 + 102 * P, T0 + 102 * P + 80_000, 1e8, 102).code == 'timed'
    # the host's clock steps an hour ahead: REMAP_AGREEING stamps in a row, then a new map
    codes = [timing.take(T0 + k * P + hour, T0 + k * P + 80_000, 1e8, k).code
             for k in range(103, 103 + REMAP_AGREEING)]
    assert codes == ['stamp'] * (REMAP_AGREEING - 1) + ['timed']
    assert timing.state == 'mapped' and timing.resyncs == 1
    rel = timing.take(T0 + 110 * P + hour, T0 + 110 * P + 80_000, 1e8, 110).releases[0]
    assert 0 <= T0 + 110 * P + 80_000 - rel.t_ns <= LINK_DELAY_NS


def test_a_stalled_writers_backlog_is_timed_by_its_stamps_and_a_clock_step_back_is_not():
    """
    A 230 ms stall of a 1 kHz header writer, then its backlog at 20 us a sample: every stamp.

    The backlog's first samples are older than the stale bound (0.1 s) on arrival, and
    less late at each sample: taken at their stamps, one WARN line.  A clock stepped back
    0.3 s after a 0.35 s silence continues the stream too, but keeps one lateness: its first
    sample is taken at its stamp, the next ones are refused until REMAP_AGREEING agree.
    """
    logs = []
    timing = StampTiming('header', log=lambda level, m: logs.append((level, m)))
    for k in range(1000):
        timing.take(T0 + k * P, T0 + k * P + 80_000, 1e8, k)
    end = T0 + 1230 * P
    for i, k in enumerate(range(1000, 1400)):
        receipt = max(T0 + k * P, end + i * 20_000) + 80_000
        tm = timing.take(T0 + k * P, receipt, 1e8, k)
        assert tm.code == 'timed' and tm.releases[0].t_ns == T0 + k * P, k
    assert [level for level, m in logs if 'backlog' in m] == [1]
    assert timing.state == 'synced' and timing.resyncs == 0

    timing = StampTiming('header')
    for k in range(1000):
        timing.take(T0 + k * P, T0 + k * P + 80_000, 1e8, k)
    back = 300 * P
    codes = [timing.take(T0 + k * P - back, T0 + k * P + 80_000, 1e8, k).code
             for k in range(1350, 1350 + REMAP_AGREEING + 1)]
    assert codes == ['timed'] + ['stamp'] * (REMAP_AGREEING - 1) + ['timed']
    assert timing.resyncs == 1
    rel = timing.take(T0 + 1360 * P - back, T0 + 1360 * P + 80_000, 1e8, 1360).releases[0]
    assert 0 <= T0 + 1360 * P + 80_000 - rel.t_ns <= LINK_DELAY_NS


def feed(clock, ks, receipts, sources):
    out = {}
    for k, r, s in zip(ks, receipts, sources):
        for rel in clock.take(int(k), int(r), int(s), int(k)).releases:
            out[rel.payload] = rel
    return out


def test_the_clock_states_first_locked_and_a_pause_resynchronises():
    logs = []
    clock = ClockTiming(log=lambda level, m: logs.append(m))
    assert clock.state == 'waiting'
    ks = np.arange(1, 600)
    true = T0 + ks * P
    true[ks > 300] += 200 * P  # a 200 ms pause after sample 300: a new phase
    out = feed(clock, ks, true + 40_000, true + 2_000)
    assert [m.split(': ')[1].split(' -> ')[0] for m in logs[:2]] == ['waiting', 'first']
    assert clock.state == 'locked' and clock.resyncs == 1
    assert any('re-synchronised' in m for m in logs)
    t = np.array([out[k].t_ns for k in ks])
    # the writer's stamps are the node's clock: every time at the writer's least delay (2 us
    # after the truth), not the receipts' (40 us), after the pause too
    assert np.abs(t[20:] - true[20:] - 2_000).max() <= 1_000


@pytest.mark.parametrize('behind_ns, placed_at, by', [
    (0, 2_000, 'source stamps'),  # the node's clock: the writer's line places the samples
    (TRANSPORT_NS // 2, 2_000 - TRANSPORT_NS // 2, 'source stamps'),  # within TRANSPORT_NS
    (3 * TRANSPORT_NS, 40_000, 'receipts'),  # further behind: another clock, the receipts
])
def test_the_writer_line_places_samples_only_while_its_stamps_are_the_nodes_clock(
        behind_ns, placed_at, by):
    clock = ClockTiming()
    ks = np.arange(1, 400)
    true = T0 + ks * P
    out = feed(clock, ks, true + 40_000, true + 2_000 - behind_ns)
    assert clock.state == 'locked' and clock.placed_by() == by
    assert clock.lead() == (38_000 + behind_ns if by == 'source stamps' else 0)
    t = np.array([out[k].t_ns for k in ks])
    assert np.abs(t[20:] - true[20:] - placed_at).max() <= 1_000, (t[20:] - true[20:])[:5]


def test_a_writer_clock_that_drifts_is_left_for_the_receipts_once_and_for_good():
    """Stamps 1000 ppm slow: the writer's line is left within 0.6 s, with one WARN line."""
    logs = []
    clock = ClockTiming(log=lambda level, m: logs.append((level, m)))
    ks = np.arange(1, 1500)
    true = T0 + ks * P
    drift = (ks * P * 1e-3).astype(np.int64)  # the stamps fall behind 1 us per ms
    out = feed(clock, ks, true + 40_000, true + 2_000 - drift)
    t = np.array([out[k].t_ns for k in ks])
    left = [m for _, m in logs if 'drift from the receipts (+1001 ppm)' in m]
    assert len(left) == 1 and clock.placed_by() == 'receipts', logs
    assert clock.lead() == 39_000  # the least delay seen: the first sample's
    # until then at most SAME_CLOCK_NS off; later on the receipts less the least delay seen
    # (39 us, at the first sample): 1-2 us after the truth, whatever the stamps do
    assert np.abs(t[:600] - true[:600]).max() <= SAME_CLOCK_NS + 2_000
    assert np.abs(t[700:] - true[700:] - 2_000).max() <= 1_000


def test_a_discovery_burst_is_no_drift_of_the_writers_clock():
    """
    The first 16 samples delivered within 0.1 ms (queued while the reader was discovered).

    The stamps' map is flat over them (slope 0: receipts bunched), which is no clock's rate:
    the writer's line goes on placing the samples, at their instants, and no drift is
    reported (taken for one, the receipts of the burst placed them: forces 26 % off).
    """
    logs = []
    clock = ClockTiming(log=lambda level, m: logs.append(m))
    ks = np.arange(1, 400)
    true = T0 + ks * P
    sent = true + 2_000
    receipt = sent + 40_000
    receipt[:16] = sent[15] + 40_000 + ks[:16] * 5_000  # one burst, 5 us apart
    out = feed(clock, ks, receipt, sent)
    assert not any('drift' in m for m in logs), logs
    assert clock.placed_by() == 'source stamps'
    t = np.array([out[k].t_ns for k in ks])
    assert np.abs(t[20:] - true[20:] - 2_000).max() <= 1_000


def test_a_backlog_goes_on_the_clock_and_a_lone_late_sample_is_held_then_released():
    clock = ClockTiming()
    ks = np.arange(1, 400)
    true = T0 + ks * P
    sent = true + 2_000
    sent[(ks > 200) & (ks <= 230)] = true[230] + 5_000  # a 30 ms stall, then the backlog
    out = feed(clock, ks, sent + 40_000, sent)
    t = np.array([out[k].t_ns for k in ks])
    assert clock.resyncs == 0 and clock.state == 'locked'
    assert np.abs(t[20:] - true[20:] - 2_000).max() <= 1_000  # at the writer's least delay
    # the last sample late after a silence, and then nothing: released by the poll
    late = T0 + 400 * P + 3 * P
    assert clock.take(400, late + 40_000, late, 400).code == 'held'
    assert clock.poll(late + 40_000 + P) == []
    (rel,) = clock.poll(late + 40_000 + 3 * P)
    assert abs(rel.t_ns - (T0 + 400 * P + 2_000)) <= 5_000  # at the writer's line


def test_a_young_line_tilted_by_a_loaded_start_does_not_outlive_its_prior():
    """
    The young clock's samples published ever later (40 us more each), then on time.

    The young line's period is 4 % long, the first on-time sample re-synchronises with that
    period as the prior, and the long line (all the samples) soon contradicts it: the period is the
    clock's again and the samples are placed at their instants.  A prior kept on would
    stretch the time axis by 4 %: every velocity, so every force, 4 % low.
    """
    clock = ClockTiming()
    ks = np.arange(1, 400)
    true = T0 + ks * P
    sent = true + 2_000 + np.where(ks <= FIRST_SAMPLES, (ks - 1) * 40_000, 0)
    out = feed(clock, ks, sent + 40_000, sent)
    assert clock.resyncs == 1 and clock.state == 'locked'
    assert clock.sent.prior is None and clock.recv.prior is None
    assert abs(clock.period - P) <= 10
    t = np.array([out[k].t_ns for k in ks])
    assert np.abs(np.diff(t[100:]) - P).max() <= 100  # the clock's spacing
    assert np.abs(t[100:] - true[100:] - 2_000).max() <= 1_000


def test_three_late_samples_catching_up_are_no_new_phase():
    """
    A loaded rig's late run: three samples 0.66, 0.58, 0.51 ms late (spaced 0.924 ms).

    Their lateness falls at each sample: a publisher catching up, not a new phase (which
    keeps its lateness); they go on the clock, and no re-synchronisation moves the phase
    by their lateness (a one-tick dip of 30 % of the force in a captured run).
    """
    clock = ClockTiming()
    ks = np.arange(1, 400)
    true = T0 + ks * P
    sent = true + 2_000
    for i, late in enumerate((660_000, 584_000, 508_000)):
        sent[199 + i] = true[199 + i] + late
    out = feed(clock, ks, sent + 40_000, sent)
    assert clock.resyncs == 0 and clock.state == 'locked'
    t = np.array([out[k].t_ns for k in ks])
    assert np.abs(t[20:] - true[20:] - 2_000).max() <= 1_000


def test_three_late_samples_at_one_lateness_keep_to_the_clock_by_their_values():
    """
    A loaded rig's late run at one lateness: three samples 0.7 ms late, spaced a period.

    By their stamps they agree on a new phase (REMAP_AGREEING); their displacements, taken
    at the clock's instants, say they were sent late: smoother on the line, where the gap
    before them is a period, than at their stamps, where it is 1.7 periods.  They go on the
    clock, and nothing re-synchronises (without the values: twice, there and back, and the
    first sample's spacing of 1.7 periods gave a one-tick dip of a fifth of the force).  A
    20 ms pause, after which the rig samples at a new phase, still re-synchronises.
    """
    ks = np.arange(1, 400)
    true = T0 + ks * P
    sent = true + 2_000
    sent[199:202] += 700_000
    u = [CASES[2].u_m(k * 1e-3) for k in ks]
    clock = ClockTiming()
    t, _ = _timed_in_order(clock, ks, sent, u)
    assert clock.resyncs == 0 and clock.state == 'locked'
    assert np.abs(t[20:] - true[20:] - 2_000).max() <= 1_000
    blind = ClockTiming()
    _timed_in_order(blind, ks, sent, [int(k) for k in ks])
    assert blind.resyncs >= 1  # the stamps alone cannot tell
    paused = true + np.where(ks > 200, 20 * P + 300_000, 0)  # a new phase after the pause
    clock = ClockTiming()
    t, _ = _timed_in_order(clock, ks, paused + 2_000,
                           [CASES[2].u_m((x - T0) * 1e-9) for x in paused])
    assert clock.resyncs == 1
    assert np.abs(t[210:] - paused[210:] - 2_000).max() <= 1_000


def test_a_pause_starts_the_wandering_evidence_again():
    """
    A 200 ms pause, then the rig's first samples late by less and less: two re-synchronisations.

    The pause's re-synchronisation is a new phase for certain, so the long hulls (the
    evidence that a phase wanders) start again with it, and the next start, onto an
    earlier sample, is no second one within REGULAR_SAMPLES.  Over DDS the long hulls
    spanning the pause took the rig for a wandering phase in 2 of 6 runs of the HIL pause
    row, which then timed its late samples by their stamps: forces to 3.4 times the offline
    maximum.
    """
    ks = np.arange(1, 1400)
    true = T0 + ks * P + np.where(ks > 1000, 200 * P + 300_000, 0)
    lates = {**{k: 900_000 for k in range(1001, 1004)}, **{k: 200_000 for k in range(1004, 1008)}}
    sent = true + 2_000 + np.array([lates.get(int(k), 0) for k in ks])
    clock = ClockTiming()
    t, states = _timed_in_order(clock, ks, sent,
                                [CASES[2].u_m((x - T0) * 1e-9) for x in true], 1e8)
    assert clock.resyncs == 2 and 'source' not in states
    long_sent = clock._long_sent  # private: the evidence the wandering check reads
    assert long_sent.last[0] == 1399 and long_sent.points < 400  # from the pause on only
    assert np.abs(t[1020:] - true[1020:] - 2_000).max() <= 1_000


@pytest.mark.parametrize('poll_ms', [None, 10, 1])
def test_a_jittery_rig_after_a_pause_is_one_new_phase(poll_ms):
    """
    A 200 ms pause, then every other sample 0.4 ms late: no three agree, yet one new phase.

    The held samples keep the period on average (a stalled writer's backlog is bunched
    instead), so after the pause ``REMAP_AGREEING`` of them re-synchronise as a pause, with
    the poll (every 10 ms as the node, or every 1 ms) or without it.  Taken for late samples
    that disagree, they were held for the stale bound (no force for 100 ms), went through a
    re-synchronisation that is no pause's, and 24 more followed.
    """
    ks = np.arange(1, 1400)
    true = T0 + ks * P + np.where(ks > 1000, 200 * P + 300_000, 0)
    sent = true + 2_000 + np.where((ks > 1000) & (ks % 2 == 1), 400_000, 0)
    logs = []
    clock = ClockTiming(log=lambda level, m: logs.append(m))
    u = [CASES[2].u_m((x - T0) * 1e-9) for x in true]
    t, states, waited = _timed_polled(clock, ks, sent, u, 1e8, poll_ms)
    assert clock.resyncs == 1 and 'source' not in states, logs
    assert any('a pause' in m for m in logs), logs
    assert waited[1000:].max() <= 6 * P  # the new phase is told by samples, not by the bound
    assert clock._long_sent.points < 400  # private: the long hulls start at the pause
    assert np.abs(t[1005:] - true[1005:] - 2_000).max() <= 1_000


@pytest.mark.parametrize('burst_only', [False, True], ids=['100 kHz', 'a burst, then silence'])
def test_stamps_closer_than_any_clocks_period_are_held_at_most_the_stale_bound(burst_only):
    """
    A publisher at 100 kHz, or 30 samples 10 us apart and then nothing: no clock's period.

    Their lines' periods are under ``MIN_PERIOD_NS``, so the young clock gets no period and
    holds them; after the stale bound (of their own span, or of silence: the poll) it times
    them by their stamps (SOURCE, one WARN), and each is answered, none held longer.
    """
    spacing, n = (10_000, 30) if burst_only else (10_000, 15_000)
    ks = np.arange(1, n + 1)
    sent = T0 + ks * spacing
    logs = []
    clock = ClockTiming(log=lambda level, m: logs.append((level, m)))
    t, states, waited = _timed_polled(clock, ks, sent, [0.0] * n, 1e8, 10, end_ms=300)
    assert clock.state == 'source' and not clock.held
    assert [m for level, m in logs if level == 1 and 'give no period' in m], logs
    assert waited.max() <= 1e8 + 10 * P
    assert np.abs(t - sent).max() <= 40_000  # at the stamp (the receipt is 40 us after it)


def test_a_backlog_after_a_silence_stays_on_the_old_clock():
    """
    A writer stalls 300 ms, then sends its backlog at 10 kHz: the old clock's samples, bunched.

    The backlog follows a silence beyond the stale bound, as a pause's samples do, but it
    does not keep the period (:meth:`ClockTiming._keeps_rate`): it is released on the old
    clock once the stream catches up, every sample at its instant, and nothing
    re-synchronises, with the poll or without it.
    """
    ks = np.arange(1, 1400)
    true = T0 + ks * P
    sent = true + 2_000
    stalled = (ks > 700) & (ks <= 1000)
    sent[stalled] = true[700] + 300 * P + (ks[stalled] - 700) * (P // 10)
    sent = np.maximum(sent, true + 2_000)
    for poll_ms in (None, 10):
        clock = ClockTiming()
        t, states, _ = _timed_polled(clock, ks, sent,
                                     [CASES[2].u_m((x - T0) * 1e-9) for x in true], 1e8,
                                     poll_ms)
        assert clock.resyncs == 0 and 'source' not in states, poll_ms
        assert np.abs(t[20:] - true[20:] - 2_000).max() <= 1_000, poll_ms


def test_receipts_delayed_for_a_stretch_are_no_drifting_clock():
    """
    A stream captured over DDS (the HIL 1 kHz timer row beside a busy core): no drift.

    The receipts' least delay is 50 us for the first 20 samples, then about 450 us for the
    next 20 (the loaded reader).  The stamps' map over 38 samples tilts by 21000 ppm: its
    newest point is a vertex by its place.  Taken for another clock for good, the receipts
    placed the samples for the rest of the run (p99.9 error 2.5 %).  A drift climbs
    throughout its span; this envelope is flat before the step, so the writer's line goes
    on placing every sample, and its times stay within 0.1 ms of the rig's instants.
    """
    d = np.load(os.path.join(os.path.dirname(__file__), 'data', 'loaded_receipts_delayed.npz'))
    logs, times = [], {}
    clock = ClockTiming(log=lambda level, m: logs.append(m))
    for k, s, r in zip(d['seq'], d['source_ns'], d['receipt_ns']):
        for rel in clock.take(int(k), int(r), int(s), int(k)).releases:
            times[rel.payload] = rel.t_ns
        assert clock.state != 'locked' or clock.placed_by() == 'source stamps', logs[-1]
    assert not any('drift' in m for m in logs), logs
    ks = np.array(sorted(times))
    late = np.array([times[k] for k in ks]) - d['true_ns'][ks - 1]
    assert np.abs(late[20:]).max() <= 100_000, np.abs(late[20:]).max()


def test_a_wandering_phase_falls_back_to_the_source_stamps_and_says_so():
    rng = np.random.default_rng(4)
    logs = []
    times = SampleTimes('clock', log=lambda level, m: logs.append((level, m)))
    true = T0 + np.cumsum(rng.uniform(0.3, 1.7, 2000) * P).astype(np.int64)
    for k, x in enumerate(true):
        times.take(int(x) + 40_000, int(x), k + 1, None, 1e8, k)
    assert times.state().state == 'source'
    assert any(level == 1 and 'fit no clock' in m for level, m in logs)


def _timed_in_order(clock, ks, sent, payloads, stale_ns=math.inf):
    times, states = [], []
    for k, s, u in zip(ks, sent, payloads):
        times += [rel.t_ns for rel in
                  clock.take(int(k), int(s) + 40_000, int(s), u, stale_ns).releases]
        states.append(clock.state)
    assert len(times) == len(ks)
    return np.array(times), states


class _Sample(float):
    """A displacement (the clock's values test reads it) that knows its place in the run."""

    def __new__(cls, u, index):
        self = super().__new__(cls, u)
        self.index = index
        return self


def _timed_polled(clock, ks, sent, payloads, stale_ns, poll_ms, end_ms=0):
    """
    Time in order, polled every ``poll_ms`` (None: never) up to ``end_ms`` after the last.

    Return the times, the states and each sample's wait from its receipt to its release,
    ns.
    """
    times, states, waited = {}, [], {}
    receipts = [int(s) + 40_000 for s in sent]
    tick = receipts[0]

    def take(rels, now):
        for rel in rels:
            k = rel.payload.index
            times[k], waited[k] = rel.t_ns, now - receipts[k]

    for i, (k, s, u) in enumerate(zip(ks, sent, payloads)):
        while poll_ms is not None and tick + poll_ms * 1_000_000 <= receipts[i]:
            tick += poll_ms * 1_000_000
            take(clock.poll(tick, stale_ns), tick)
        take(clock.take(int(k), receipts[i], int(s), _Sample(u, i), stale_ns).releases,
             receipts[i])
        states.append(clock.state)
    while poll_ms is not None and tick + poll_ms * 1_000_000 <= receipts[-1] + end_ms * 1_000_000:
        tick += poll_ms * 1_000_000
        take(clock.poll(tick, stale_ns), tick)
    assert len(times) == len(ks)
    return (np.array([times[i] for i in range(len(ks))]), states,
            np.array([waited[i] for i in range(len(ks))]))


def test_a_loaded_start_is_told_from_a_wandering_phase_by_its_values():
    """
    Late runs and catch-up bursts at the start bend the young stamps as a wandering phase does.

    Timed by those stamps, the bursts' samples are 20 us apart on values 1 ms apart: the
    velocity jumps fiftyfold (forces of eight times the model's over DDS).  Late runs over
    the first 16 samples leave the young clock's last third on time: its line is the
    clock's, whatever the payloads.  Late runs up to its last sample (every one from the
    12th on) bend both envelopes; with payloads that are no displacement the stamps alone
    cannot tell, and it is SOURCE, reported.  With the displacements as payloads the values
    are smoother on the line: the clock locks.  A true wandering phase with its
    displacements stays SOURCE: on the line its velocity jumps instead.
    """
    m = pubs.loaded_start()
    ks, true, sent = m.seq, m.true_ns, m.source_ns
    assert max(pubs.LOADED_START_NS) < FIRST_SAMPLES
    for payloads in ([float(x) for x in m.u], [int(k) for k in ks]):
        t, states = _timed_in_order(ClockTiming(), ks, sent, payloads)
        assert 'source' not in states
        assert np.abs(t - true - 2_000).max() <= 1_000
    m = pubs.loaded_start(late_ns=pubs.LOADED_START_LONG_NS)
    ks, sent = m.seq, m.source_ns
    assert max(pubs.LOADED_START_LONG_NS) == FIRST_SAMPLES
    _, states = _timed_in_order(ClockTiming(), ks, sent, [float(x) for x in m.u])
    assert 'source' not in states
    _, states = _timed_in_order(ClockTiming(), ks, sent, [int(k) for k in ks])
    assert 'source' in states
    rng = np.random.default_rng(4)
    true = T0 + np.cumsum(rng.uniform(0.3, 1.7, 2000) * P).astype(np.int64)
    u = [CASES[2].u_m((x - true[0]) * 1e-9) for x in true]
    times = SampleTimes('clock')
    for k, (x, v) in enumerate(zip(true, u)):
        times.take(int(x) + 40_000, int(x), k + 1, None, 1e8, v)
    assert times.state().state == 'source'


def test_a_fixed_rate_locks_from_the_first_sample_line():
    clock = ClockTiming(rate_hz=1000.0)
    ks = np.arange(1, 50)
    true = T0 + ks * P
    out = feed(clock, ks, true + 40_000, true)
    assert clock.period == P
    assert all(out[k].t_ns == true[k - 1] for k in ks[20:])  # the writer's stamps: no delay
