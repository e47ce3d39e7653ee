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


"""The node under load, over DDS: latency and input rates (section ``node``)."""

from __future__ import annotations

import re
import time
from typing import Callable, Optional

import numpy as np

from .processes import Probe, start_process, stop_process, target_command
from .report import spread_text, Table


#: A gap between two passes of the latency probe's loop beyond which the probe's own process
#: counts as descheduled during that probe (ns).
_OWN_STALL_NS = 2_000_000
#: The timer path's label (its target is bare p99 + one tick).
_TIMER = 'damper_node, step_on: timer (1 kHz)'
#: A probe that no force of its step's sign answers within this is a miss (ns); misses count
#: as this long in the percentiles.
_MISS_NS = 500_000_000


class _VoidProbe(Exception):
    """The benchmark's own stream had a gap right before a probe: fire it again."""


class _LatencyStream:
    """
    The rig side of the latency probe: a 1 kHz stream of a held value, a step every ``HOLD_NS``.

    A probe is the step's first sample; the first force of the step's sign received after
    its publish answers it.  Every path's output follows the sign of the last step (the
    relay's force is the sample itself; damper_node's F_d is thousands of N on the step's
    segment and, while the value is held, a residual of tens of N of that sign), so a
    force of the new sign is one that includes the step, whatever its size: a step after
    an irregular stretch of input is a slower line, a smaller force, answered as early.
    A probe is fired only once the path has settled: the last force received has the
    previous step's sign, the previous probe was at least ``HOLD_NS`` and its answer at
    least ``AFTER_HIT_NS`` ago, and the benchmark's own stream has been regular (no gap
    over 2 periods between two publishes in the last 5 periods); a probe that waits for
    that is counted as deferred.  The steps alternate in sign.
    """

    PERIOD_NS = 1_000_000  # the stream: 1 kHz
    GAP_NS = 2 * PERIOD_NS  # a longer interval between two publishes is a gap in the stream
    HOLD_NS = 5_000_000  # a step every 5 ms (F_d settles to its residual within a tick)
    AFTER_HIT_NS = 3_000_000
    STEP_M = 0.001  # +-1 mm

    def __init__(self, probe: 'Probe') -> None:
        self.probe = probe
        self.u = 0.0
        self.next_ns = time.monotonic_ns()
        self.last_pub_ns = self.next_ns
        self.regular_since_ns = self.next_ns  # start of the current stretch without a publish gap
        self.stalled = False  # the benchmark's own loop had a gap over _OWN_STALL_NS
        self.t_probe = 0  # publish time of the last probe

    def _publish(self, now: int) -> None:
        self.probe.pub.publish(self.probe.Float64(data=self.u))
        if now - self.last_pub_ns > self.GAP_NS:
            self.regular_since_ns = now
        self.last_pub_ns = now

    def run(self, until_ns: int, answer: Optional[Callable[[], bool]] = None) -> None:
        """Stream the held value until ``until_ns`` or until ``answer()`` is true."""
        probe = self.probe
        last = time.monotonic_ns()
        while True:
            now = time.monotonic_ns()
            self.stalled = self.stalled or now - last > _OWN_STALL_NS
            last = now
            if now >= until_ns or (answer is not None and answer()):
                return
            if now >= self.next_ns:
                self._publish(now)
                self.next_ns += self.PERIOD_NS
                if self.next_ns < now:  # descheduled: no burst to catch up
                    self.next_ns = now + self.PERIOD_NS
            # wait for a force or for the next publish, whichever comes first: the benchmark
            # wakes as a rig would, not in a busy loop beside the processes it measures
            probe.executor.spin_once(timeout_sec=max(0, self.next_ns - time.monotonic_ns()) * 1e-9)

    def settle(self, sign: float, not_before_ns: int) -> bool:
        """
        Hold until the next probe may be fired (see the class); ``sign``: the held step's.

        False if that took more than 1 s.
        """
        arrivals = self.probe.arrivals

        def settled() -> bool:
            now = time.monotonic_ns()
            return (
                now >= not_before_ns
                and now - self.regular_since_ns >= 5 * self.PERIOD_NS
                and now - self.last_pub_ns < self.GAP_NS
                and bool(arrivals)
                and arrivals[-1][1] * sign > 0.0
            )

        deadline = time.monotonic_ns() + 1_000_000_000
        self.run(deadline, settled)
        return settled()

    def fire(self, sign: float) -> tuple[Optional[float], bool]:
        """
        Publish a step of ``sign``; return (latency in ms or None for a miss, own stall during it).

        Raises :class:`_VoidProbe`, publishing nothing, if the benchmark's own stream has a
        gap right before it (the process descheduled since :meth:`settle`): a step after a
        gap is another input (a slower line, or after ``input_timeout`` a stale gap that
        the node bridges by a translation), not the probe's.
        """
        probe = self.probe
        t_pub = time.monotonic_ns()
        if t_pub - self.last_pub_ns > self.GAP_NS:
            raise _VoidProbe
        probe.arrivals.clear()
        self.stalled = False
        self.u = self.STEP_M * sign
        self.t_probe = t_pub
        self._publish(t_pub)
        self.next_ns = t_pub + self.PERIOD_NS
        arrivals = probe.arrivals

        def answered() -> bool:
            return any(F * sign > 0.0 for _, F in arrivals)

        self.run(t_pub + _MISS_NS, answered)
        for _ in range(50):  # what arrived while this process was descheduled is taken before
            if answered():  # giving up (with its late arrival time): a stall of ours is no miss
                break
            probe.executor.spin_once(timeout_sec=0.0)
        hit = next((t for t, F in arrivals if F * sign > 0.0), None)
        return (None if hit is None else (hit - t_pub) * 1e-6), self.stalled


def _grid_wakeups(seconds: float) -> np.ndarray:
    """Return the periods (ms) of a plain loop sleeping to a 1 kHz grid: the wake-up jitter."""
    stamps, due = [], time.monotonic_ns()
    end = due + int(seconds * 1e9)
    while due < end:
        due += 1_000_000
        wait = due - time.monotonic_ns()
        if wait > 0:
            time.sleep(wait * 1e-9)
        stamps.append(time.monotonic_ns())
    return np.diff(stamps) * 1e-6


def _p99_above(
    node: np.ndarray, bare: np.ndarray, resamples: int = 2000
) -> tuple[float, float, float]:
    """Return p99(node) - p99(bare) (ms) and its 5 % and 95 % bootstrap percentiles."""
    rng = np.random.default_rng(0)  # fixed: the interval of given data is reproducible
    diff = [
        np.percentile(rng.choice(node, node.size), 99)
        - np.percentile(rng.choice(bare, bare.size), 99)
        for _ in range(resamples)
    ]
    lo, hi = np.percentile(diff, [5, 95])
    return float(np.percentile(node, 99) - np.percentile(bare, 99)), float(lo), float(hi)


def bench_node_latency(quick: bool, env: dict) -> Table:
    from diagnostic_msgs.msg import DiagnosticArray  # noqa: PLC0415

    probes = 100 if quick else 400
    reps = 1 if quick else 6
    table = Table(
        'End-to-end latency: publish a displacement sample -> receive the first force that'
        ' includes it (round trip through the node, one machine, monotonic clock)',
        [
            'path',
            'p50 [ms]',
            'p99 [ms]',
            'max [ms]',
            'probes (misses [with a stall of our own], deferred, void, resyncs)',
            'node: re-anchors, dropped steps',
            'p99 of each repetition [ms]',
            'p99 above the bare hop [ms] (90 % interval)',
            'p99 of the probes the benchmark ran through [ms] (probes)',
        ],
    )
    cases = [
        ('bare relay (republish in the callback)', 'relay', ()),
        # the probe stream takes each value as it publishes it and restarts its grid at each
        # probe: a source-stamped publisher, not a sample clock (input_stamp: source)
        (_TIMER, 'damper', ('-p', 'input_stamp:=source')),
        ('damper_node, step_on: input', 'damper',
         ('-p', 'step_on:=input', '-p', 'input_stamp:=source')),
        # the peer that shows what timer_slack buys: the kernel's default slack
        ('damper_node, step_on: timer, timer_slack: 0 (the kernel default)', 'damper',
         ('-p', 'input_stamp:=source', '-p', 'timer_slack:=0.0')),
    ]
    #: the targets: (path, allowance over the bare p99 [ms], its name)
    targets = ((_TIMER, 1.0, 'bare p99 + one tick'),
               ('damper_node, step_on: input', 0.2, 'bare p99 + 0.2 ms'))
    grid_s = 2.0 if quick else 5.0
    grid = _grid_wakeups(grid_s)  # before any node runs: the machine alone
    probe = Probe()
    out: dict[str, list[list[float]]] = {label: [] for label, _, _ in cases}
    clean: dict[str, list[float]] = {
        label: [] for label, _, _ in cases
    }  # probes without a stall of our own
    counts = {
        label: {
            'misses': 0,
            'misses_own': 0,
            'reanchors': 0,
            'dropped': 0,
            'deferred': 0,
            'void': 0,
            'resyncs': 0,
        }
        for label, _, _ in cases
    }
    diag: list[dict[str, str]] = []  # key-values of damper_node's statuses
    probe.node.create_subscription(
        DiagnosticArray,
        '/diagnostics',
        lambda m: diag.extend(
            {kv.key: kv.value for kv in s.values}
            for s in m.status
            if s.hardware_id == 'damper_ros'
        ),
        10,
    )
    try:
        # interleaved (relay, timer, input, relay, ...) so that the machine's stalls hit
        # every path alike
        for _ in range(reps):
            for label, kind, extra in cases:
                lat: list[float] = []
                out[label].append(lat)
                count = counts[label]
                proc = start_process(target_command(kind, 'events', extra), env)
                try:
                    if not probe.wait_for(
                        lambda: probe.pub.get_subscription_count() > 0
                        and probe.node.count_publishers('force') > 0,
                        20.0,
                    ):
                        raise RuntimeError(f'{label}: no discovery')
                    stream = _LatencyStream(probe)
                    stream.run(time.monotonic_ns() + 100_000_000)  # warm up at rest, then
                    stream.u = -_LatencyStream.STEP_M  # a step to the first probe's opposite
                    stream.run(time.monotonic_ns() + 100_000_000)
                    sign = 1.0
                    t_prev = t_answer = (
                        time.monotonic_ns()
                    )  # (the warm-up's step: the first probe's due)
                    failures = 0
                    while len(lat) < probes:
                        if failures > 50:
                            raise RuntimeError(f'{label}: the probe cannot settle ({count})')
                        due = max(
                            t_prev + _LatencyStream.HOLD_NS, t_answer + _LatencyStream.AFTER_HIT_NS
                        )
                        if not stream.settle(-sign, due):
                            # the output has not taken the held step's sign in 1 s (a step the
                            # node bridged by a translation): step back, unmeasured, and go on
                            count['resyncs'] += 1
                            failures += 1
                            stream.u, sign = -stream.u, -sign
                            t_prev = t_answer = time.monotonic_ns()
                            continue
                        if time.monotonic_ns() > due + 1_000_000:
                            count['deferred'] += 1
                        try:
                            ms, stalled = stream.fire(sign)
                        except _VoidProbe:
                            count['void'] += 1
                            failures += 1
                            continue
                        failures = 0
                        t_prev = stream.t_probe
                        t_answer = time.monotonic_ns()
                        if ms is None:
                            count['misses'] += 1
                            count['misses_own'] += stalled
                            ms = _MISS_NS * 1e-6
                        lat.append(ms)
                        if not stalled:
                            clean[label].append(ms)
                        sign = -sign
                    if kind != 'relay':  # the node's own counters, from its next status
                        diag.clear()
                        if probe.wait_for(lambda: bool(diag), 3.0):
                            count['reanchors'] += int(diag[-1]['reanchors'])
                            count['dropped'] += int(diag[-1]['dropped_steps'])
                finally:
                    stop_process(proc)
    finally:
        probe.close()
    kind_of = {label: kind for label, kind, _ in cases}
    pooled = {label: np.array([x for lat in runs for x in lat]) for label, runs in out.items()}
    bare = pooled[cases[0][0]]
    for label, runs in out.items():
        a = pooled[label]
        if not len(a):
            table.rows.append([label, '-', '-', '-', '0', '-', '-', '-', '-'])
            continue
        per_rep = [float(np.percentile(lat, 99)) for lat in runs if lat]
        c, n = clean[label], counts[label]
        above = '-'
        if label != cases[0][0] and len(bare):
            d, lo, hi = _p99_above(a, bare)
            above = f'{d:+.3f} ({lo:+.2f}..{hi:+.2f})'
        table.rows.append(
            [
                label,
                f'{np.percentile(a, 50):.3f}',
                f'{np.percentile(a, 99):.3f}',
                f'{a.max():.2f}',
                (
                    f"{len(a)} ({n['misses']} [{n['misses_own']}], {n['deferred']}, {n['void']},"
                    f" {n['resyncs']})"
                ),
                f"{n['reanchors']}, {n['dropped']}" if kind_of[label] != 'relay' else '-',
                spread_text(per_rep, '{:.2f}'),
                above,
                f'{np.percentile(c, 99):.3f} ({len(c)})' if c else '-',
            ]
        )
    if len(bare):
        b99 = float(np.percentile(bare, 99))
        for label, slack, what in targets:
            if len(pooled[label]):
                got = float(np.percentile(pooled[label], 99))
                table.target(
                    f'{label}: p99 <= {what} ({b99 + slack:.3f} ms)', f'{got:.3f} ms',
                    got <= b99 + slack,
                )
    table.notes.append(
        'the benchmark streams displacement at 1 kHz, as a rig does: the held value, with a step'
        f" of +-1 mm every {_LatencyStream.HOLD_NS / 1e6:g} ms; a probe is the step's first"
        " sample, and the first force of the step's sign after its publish answers it (each"
        " path's output follows the sign of the last step: the relay's force is the sample"
        " itself, damper_node's F_d keeps a residual of tens of N of that sign while the value"
        ' is held, so a step after an irregular stretch of input, a slower line and a smaller'
        ' force, is answered as early).  A probe is fired once the previous one has settled (the'
        f' last force of its sign, at least {_LatencyStream.HOLD_NS / 1e6:g} ms since it and'
        f" {_LatencyStream.AFTER_HIT_NS / 1e6:g} ms since its answer) and the benchmark's own"
        " stream has been regular for 5 ms; 'deferred': probes that waited more than 1 ms"
        " beyond that; 'void': probes not fired because the benchmark's own stream had a gap"
        " right before them (fired again); 'resyncs': the output had not taken the held step's"
        ' sign within 1 s (the node had bridged that step by a translation), so the held value'
        f' was stepped back, unmeasured.  A probe unanswered within {_MISS_NS / 1e6:g} ms is a'
        " miss and counts as that long (in brackets: misses during which the benchmark's own"
        ' process was descheduled; what arrived meanwhile is taken before a probe is given up). '
        " 'node: re-anchors, dropped steps': damper_node's own counters (its status after the"
        ' probes; summed over the repetitions): a gap in its input beyond input_timeout, or a lag'
        ' beyond input_timeout + max_substeps dt (the node descheduled that long), is bridged by'
        ' a translation without a velocity impulse, by design, so a step inside such a gap is not'
        ' answered by a force of its sign: a miss.  All with the EventsExecutor; damper_node'
        ' with input_stamp: source, as the probe stream takes each value when it publishes it'
        ' and restarts its 1 kHz grid at each probe (no sample clock to recover).  The last'
        " path is the timer path on the kernel's default timer slack (timer_slack: 0; 50 us"
        ' on Linux), a peer in the same run for what the default timer_slack (1 us) changes.'
    )
    table.notes.append(
        f'{reps} repetitions of {probes} probes, interleaved across the paths; p50/p99/max pool'
        ' them.  The p99 is set by the processes being descheduled for tens of ms (the'
        " max column), and it moves by several ms from one repetition to the next.  'above the"
        " bare hop': the pooled p99's difference, with the 5th..95th percentile of that"
        " difference over 2000 bootstrap resamples of each path's probes (probes taken as"
        " independent; the machine's stalls come in clusters, so the true interval is wider). "
        " The last column keeps only the probes during which the benchmark's own process ran"
        f' without a gap of more than {_OWN_STALL_NS / 1e6:g} ms between two passes of its loop'
        " (its own stalls inflate every path's figure alike); the node's and DDS's stalls"
        ' still count there.  The targets are stated for the p99 column.'
    )
    table.notes.append(
        "the machine's own periodic wake-ups, which a timer-driven path pays on top of the hop"
        ' (the relay is woken by the sample alone): a plain Python loop sleeping to a 1 kHz grid,'
        f' no rclpy, {grid_s:g} s before the nodes ran: period p50 / p99 / max'
        f' {np.percentile(grid, 50):.3f} / {np.percentile(grid, 99):.3f} / {grid.max():.2f} ms,'
        f' {(grid > 1.5).mean() * 100:.1f} % of the periods longer than 1.5 ms.'
    )
    return table


def bench_node_rate(quick: bool, env: dict) -> Table:
    duration = 1.5 if quick else 3.0
    rates = (1000, 5000, 10000, 20000)
    configs = (('events', 'reliable'),) if quick else (
        ('events', 'reliable'), ('events', 'sensor_data'),
        ('single_threaded', 'reliable'), ('single_threaded', 'sensor_data'))
    table = Table(
        'Highest input rate without losing samples (damper_node, default parameters but the'
        f' executor and input_qos, {duration:g} s per rate)',
        ['executor', 'input_qos', 'offered rate [samples/s]', 'sent', 'received by the node',
         'lost', 'lost, as the node counts them (sequence gaps)', 'rejected'],
    )
    from diagnostic_msgs.msg import DiagnosticArray  # noqa: PLC0415
    import rclpy  # noqa: PLC0415

    probe = Probe()
    latest: dict[str, str] = {}
    highest: dict[tuple[str, str], int] = {}

    def on_diag(msg) -> None:
        for s in msg.status:
            if s.hardware_id == 'damper_ros':
                latest.clear()
                latest.update({kv.key: kv.value for kv in s.values})

    probe.node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    try:
        for executor, qos in configs:
            highest[(executor, qos)], lossless = 0, True
            for rate in rates:
                proc = start_process(target_command('damper', executor, (
                    '-p', 'diagnostics_period:=0.25', '-p', f'input_qos:={qos}')), env)
                rig = start_process(
                    ['damper_ros.ros.rig', '--case', '2', '--rate', str(rate), '--duration',
                     str(duration)],
                    env,
                )
                try:
                    rig.wait(duration + 30)
                    text = rig.stderr.read() if rig.stderr else ''
                    m = re.search(r'done: (\d+) samples', text)
                    sent = int(m.group(1)) if m else -1
                    latest.clear()
                    probe.wait_for(
                        lambda: bool(latest)
                        and int(latest.get('samples_received', '0')) >= sent, 3.0
                    )
                    probe.spin_for(0.6)  # one more diagnostics period
                    recv = int(latest.get('samples_received', '0'))
                    rej = sum(int(latest.get(k, '0')) for k in (
                        'rejected_nonfinite', 'rejected_displacement', 'rejected_velocity',
                        'rejected_order'))
                    lost = max(sent - recv, 0)
                    table.rows.append([executor, qos, str(rate), str(sent), str(recv), str(lost),
                                       latest.get('samples_lost', '-'), str(rej)])
                    lossless = lossless and sent > 0 and lost == 0  # this and every lower rate
                    if lossless:
                        highest[(executor, qos)] = rate
                    if rate == 10000 and (executor, qos) == ('events', 'reliable'):
                        table.target(
                            '10k samples/s reach the node without loss',
                            f'{lost} lost of {sent}',
                            sent > 0 and recv >= sent,
                        )
                finally:
                    stop_process(rig)
                    stop_process(proc)
    finally:
        probe.close()
    del rclpy
    table.notes += [
        ('the rig publishes from its own process with a sleep-paced loop (reliable QoS, depth'
         " 10000; the node's input_depth 10000); `received` is the node's `samples_received`"
         ' diagnostic, `counted` its `samples_lost` (gaps in the publication sequence numbers).'),
        'highest offered rate without loss, every lower rate lossless too: ' + ', '.join(
            f'{e} / {q}: {r or "none"}' + (' samples/s' if r else '')
            for (e, q), r in highest.items()) + '.',
    ]
    return table
