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
Simulated publishers and a simulated node, for the sample-timing matrix (no ROS).

A :class:`Publisher` samples a displacement signal at instants of the node's clock (the
truth) and publishes each sample as a rig or a bridge would: with publish jitter, late
samples and the backlog behind them, stalls, a loaded stretch, loss, a pause, a change of
rate, a clock of its own (offset, skew, a step) that stamps the DDS source stamps, stamps it
sets itself, a restart.  Its messages carry what the node's message info carries: the
publication sequence number, the source stamp and the receipt.  :func:`run_node` takes them
as ``damper_node`` does (timer mode: at each 1 kHz tick; input mode: as they arrive) through
:class:`~damper_ros.core.stream.LiveStepper`; :func:`judge` compares every output force with
the offline model fed the true samples at their true times.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import math
from typing import Optional

from damper_ros.core.cases import CASES
from damper_ros.core.params import ModelParams, NodeSettings
from damper_ros.core.simulate import force_error, run_samples
from damper_ros.core.stream import LiveStepper, WARN
import numpy as np

#: A wall-clock epoch, ns: beyond what a float holds exactly.
T0 = 1_797_000_000_000_000_000
MS = 1_000_000


@dataclass(frozen=True)
class Publisher:
    """How one writer samples and publishes (times in s unless named ``_ns``)."""

    rate: float = 1000.0
    duration: float = 2.0
    start: float = 0.0  # its first sample, s after T0
    jitter_ns: float = 15_000.0  # mean of its exponential publish delay
    late_share: float = 0.05  # samples published after an extra delay (the ones after wait)
    late_max_ns: float = 2_000_000.0
    stall_every: float = 0.0  # it stalls for ``stall`` every this often, then sends the backlog
    stall: float = 0.0
    start_stall: float = 0.0  # it stalls this long after its first sample, then catches up
    load: tuple = ()  # (start, length, lag_ns): a loaded stretch, its samples up to lag_ns late
    hiccups: tuple = ()  # (per second, longest s): the rig is descheduled, then sends its backlog
    loss: float = 0.0  # share of the samples lost in transport
    pause: tuple = ()  # (at, length): no samples, then sampling goes on at a new phase
    rate_change: tuple = ()  # (at, new rate)
    skew_ppm: float = 0.0  # its oscillator runs this fast: its rate, and its stamps' clock
    clock_offset_ns: int = 0  # its clock minus the node's (stamps only)
    clock_step: tuple = ()  # (at, step_ns): its clock steps (stamps only)
    irregular: bool = False  # samples at random intervals of 0.3-1.7 periods, sent at once
    stamp_noise_ns: float = 0.0  # it sets its own source stamps, off by +- this
    # the least delay to the node's receipt and the mean of the exponential delay above it:
    # as measured between two processes on one host (least 7 us, median 54 us)
    transport_ns: float = 10_000.0
    transport_jitter_ns: float = 40_000.0
    seq_start: int = 1
    signal: int = 2  # the case of the paper it samples
    values: Optional[float] = None  # publish this value instead of the signal (NaN, 5.0 m)
    stamp_offset_ns: int = 0  # add to every source stamp (a stamp a day ahead)
    header_offset_ns: int = 0  # a JointState's header.stamp: its host's clock minus the node's
    header_odd: tuple = ()  # (at, offset_ns): one header stamp that far off
    burst: tuple = ()  # (at, n): n samples from ``at`` received at once (the reader stalled)
    send_ns: float = 0.0  # the least time between two publishes: a backlog goes out this slowly


@dataclass
class Messages:
    """One writer's messages, in publication order."""

    true_ns: np.ndarray  # sampling instants, node clock
    u: np.ndarray
    seq: np.ndarray
    source_ns: np.ndarray
    receipt_ns: np.ndarray
    writer: int = 0
    kept: np.ndarray = field(default=None)  # not lost in transport
    header_ns: np.ndarray = field(default=None)  # a JointState's header.stamp


def publish(pub: Publisher, seed: int = 0, writer: int = 0) -> Messages:
    """Return the messages of ``pub`` (sampling, publication, stamps, delivery)."""
    rng = np.random.default_rng(seed)
    case = CASES[pub.signal]
    skew = pub.skew_ppm * 1e-6
    period = 1e9 / pub.rate / (1 + skew)
    n_max = int(pub.duration * pub.rate * 1.5) + 10
    t = np.empty(n_max)
    k, now = 0, pub.start * 1e9
    end = (pub.start + pub.duration) * 1e9
    while now <= end and k < n_max:
        t[k] = now
        k += 1
        p = period
        if pub.rate_change and now >= (pub.start + pub.rate_change[0]) * 1e9:
            p = 1e9 / pub.rate_change[1] / (1 + skew)
        step = p * (rng.uniform(0.3, 1.7) if pub.irregular else 1.0)
        if pub.pause and now < (pub.start + pub.pause[0]) * 1e9 <= now + step:
            step += pub.pause[1] * 1e9
        now += step
    t = np.round(t[:k])  # whole ns: the values are taken at the times judged
    n = len(t)
    rel = (t - pub.start * 1e9) * 1e-9
    u = np.array([case.u_m(x) for x in rel]) if pub.values is None else np.full(n, pub.values)
    delay = rng.exponential(pub.jitter_ns, n)
    late = rng.random(n) < pub.late_share
    delay[late] += rng.uniform(0, pub.late_max_ns, late.sum())
    sent = t + delay
    if pub.stall_every and pub.stall:
        phase = np.mod(rel, pub.stall_every)
        inside = phase > pub.stall_every - pub.stall
        sent[inside] = np.maximum(sent[inside], (t[inside] + (pub.stall_every - phase[inside])
                                                 * 1e9))
    if pub.hiccups:
        per_s, longest = pub.hiccups
        for a in np.sort(rng.uniform(0, pub.duration, rng.poisson(per_s * pub.duration))):
            end = a + rng.uniform(0, longest)
            inside = (rel >= a) & (rel < end)
            sent[inside] = np.maximum(sent[inside], (pub.start + end) * 1e9)
    if pub.start_stall:
        inside = (rel > 0) & (rel <= pub.start_stall)
        sent[inside] = np.maximum(sent[inside], (pub.start + pub.start_stall) * 1e9)
    if pub.load:
        a, length, lag = pub.load
        inside = (rel >= a) & (rel < a + length)
        x = (rel[inside] - a) / length
        sent[inside] += lag * (0.5 + 0.5 * np.abs(np.sin(x * 17.0)))
    sent = np.maximum.accumulate(sent)  # a writer publishes in order
    if pub.send_ns:  # each publish at least send_ns after the last
        step = np.arange(n) * pub.send_ns
        sent = np.maximum.accumulate(sent - step) + step
    if pub.irregular:  # each value is taken as it is published
        # sampled as published, each publish at least a microsecond after the last
        step = np.arange(n) * 1_000.0
        t = np.round(np.maximum.accumulate(sent - step) + step)
        sent = t
        rel = (t - pub.start * 1e9) * 1e-9  # (whole ns: the values at the times judged)
        if pub.values is None:
            u = np.array([case.u_m(x) for x in rel])
    clock = sent * (1 + skew) + pub.clock_offset_ns
    if pub.clock_step:
        clock[rel >= pub.clock_step[0]] += pub.clock_step[1]
    if pub.stamp_noise_ns:
        clock = t + rng.uniform(-pub.stamp_noise_ns, pub.stamp_noise_ns, n)
    receipt = sent + pub.transport_ns + rng.exponential(pub.transport_jitter_ns, n)
    receipt = np.maximum.accumulate(receipt)  # reliable, in order
    if pub.burst:
        i0 = int(np.searchsorted(rel, pub.burst[0]))
        i1 = min(i0 + pub.burst[1], n) - 1
        receipt[i0:i1 + 1] = receipt[i1]

    def to_int(a):  # relative ns as integers first: T0 + a in floats rounds to 256 ns
        return T0 + np.round(a).astype(np.int64)

    kept = rng.random(n) >= pub.loss
    header = to_int(t) + pub.header_offset_ns
    if pub.header_odd:
        header[int(np.searchsorted(rel, pub.header_odd[0]))] += pub.header_odd[1]
    return Messages(to_int(t), u, np.arange(pub.seq_start, pub.seq_start + n),
                    to_int(clock) + pub.stamp_offset_ns, to_int(receipt), writer, kept, header)


#: A simulated loaded start that a young clock took for a wandering phase: the extra delay
#: of each late sample among the first 16, ns (the rest go out 2 us after their instant).
LOADED_START_NS = {2: 1_601_928, 3: 1_075_461, 7: 845_868, 12: 432_384, 13: 1_524_455,
                   15: 1_582_182, 16: 903_526}
#: ... and one whose late runs go on to the 24th sample: from the 12th on every sample is
#: late (a late run, then the catch-up burst behind it), so the young clock's last half is.
LOADED_START_LONG_NS = {**LOADED_START_NS, 17: 1_683_459, 18: 1_425_113, 20: 969_246,
                        21: 539_039, 22: 713_757, 23: 640_151, 24: 1_457_975}


def loaded_start(n: int = 400, late_ns: Optional[dict] = None) -> Messages:
    """
    Return a 1 kHz rig on its clock whose first samples go out in late runs and bursts.

    Each sample is published at its instant plus 2 us, the late ones (``late_ns``, default
    ``LOADED_START_NS``) later still, and never within 20 us of the one before: the samples
    behind a late one go out in a catch-up burst.  Received 40 us after each publish; Case
    2's displacements.
    """
    late_ns = LOADED_START_NS if late_ns is None else late_ns
    ks = np.arange(1, n + 1)
    true = T0 + (ks - 1) * 1_000_000
    sent, prev = np.empty(n, dtype=np.int64), 0
    for i, k in enumerate(ks):
        prev = max(int(true[i]) + 2_000 + late_ns.get(int(k), 0), prev + 20_000)
        sent[i] = prev
    u = np.array([CASES[2].u_m(i * 1e-3) for i in range(n)])
    return Messages(true, u, ks, sent, sent + 40_000, kept=np.ones(n, dtype=bool), header_ns=true)


@dataclass
class NodeRun:
    """What the simulated node did."""

    outputs: list  # (model time ns, F N, the node's time when it made it ns)
    stepper: LiveStepper
    health: list  # (time ns, level, messages) every 0.25 s
    first_receipt: int = 0


def run_node(streams: list, step_on: str = 'timer', settings: Optional[dict] = None,
             params: Optional[ModelParams] = None, seed: int = 0, take_delay_ns: float = 20_000.0,
             stall_every_ns: float = 0.0, stall_ns: float = 0.0,
             input_stamp: str = 'clock') -> NodeRun:
    """
    Run a LiveStepper on the merged messages of ``streams`` as damper_node takes them.

    Timer mode takes every message received by a tick at that tick (1 kHz), then polls and
    ticks; input mode takes each at its receipt plus an exponential ``take_delay_ns`` and
    polls every 5 ms.  ``stall_every_ns``/``stall_ns``: the node itself is descheduled
    that long that often (everything it would do meanwhile waits for the end).
    ``input_stamp: header`` hands each message's header stamp as a JointState does.
    """
    header = input_stamp == 'header'
    return _run_node(streams, step_on, settings, params, seed, take_delay_ns, stall_every_ns,
                     stall_ns, input_stamp, header)


def _run_node(streams, step_on, settings, params, seed, take_delay_ns, stall_every_ns,
              stall_ns, input_stamp, header) -> NodeRun:
    """:func:`run_node`'s loop."""
    rng = np.random.default_rng(seed + 1000)
    ns = NodeSettings.from_mapping({'step_on': step_on, 'input_stamp': input_stamp,
                                    **(settings or {})})
    st = LiveStepper(params or ModelParams(), ns)
    msgs = []
    for m in streams:
        for j in np.flatnonzero(m.kept):
            msgs.append((int(m.receipt_ns[j]), int(m.source_ns[j]), int(m.seq[j]),
                         float(m.u[j]), int(m.header_ns[j]), m.writer))
    msgs.sort(key=lambda x: (x[0], x[5], x[2]))  # by receipt; one writer's in its order
    run = NodeRun([], st, [], msgs[0][0] if msgs else 0)

    def when(t: float) -> float:  # the node's stalls: what falls inside waits for the end
        if stall_every_ns and (t % stall_every_ns) < stall_ns:
            return t - (t % stall_every_ns) + stall_ns
        return t

    def emit(outs, now):
        for o in outs:
            run.outputs.append((o.t_ns, o.F, now))

    last_health = [None]
    mark = [st.counters.copy()]

    def health(now):
        if last_health[0] is None or now - last_health[0] >= 250 * MS:
            h = st.health(now, st.counters.minus(mark[0]))
            mark[0] = st.counters.copy()
            run.health.append((now, h.level, h.messages))
            last_health[0] = now

    if not msgs:
        return run
    end = msgs[-1][0] + 300 * MS
    if step_on == 'timer':
        j = 0
        tick = msgs[0][0] - msgs[0][0] % MS + MS
        while tick <= end:
            now = int(when(tick))
            while j < len(msgs) and msgs[j][0] <= now:
                r, s, q, u, h, _ = msgs[j]
                st.on_message(u, r, s, q, header_ns=h if header else None, now_ns=now)
                j += 1
            emit(st.poll(now), now)
            emit(st.on_tick(now), now)
            health(now)
            tick = max(tick + MS, now - now % MS + MS)
    else:
        events = []
        take = 0
        for j, (r, s, q, u, h, _) in enumerate(msgs):  # handed over in the order received
            take = max(take, int(when(r + rng.exponential(take_delay_ns))))
            events.append((take, 0, j, r, s, q, u, h))
        t = msgs[0][0]
        while t <= end:  # damper_node's steady poll (WAKE_POLL_S)
            events.append((int(when(t)), 1, 0, 0, 0, 0, 0.0, 0))
            t += 5 * MS
        events.sort(key=lambda e: e[:3])
        clock = 0
        for take, kind, _, r, s, q, u, h in events:
            clock = max(clock, take)
            if kind == 0:
                emit(st.on_message(u, r, s, q, header_ns=h if header else None,
                                   now_ns=clock)[1], clock)
            else:
                emit(st.poll(clock), clock)
            health(clock)
    return run


@dataclass
class Judgement:
    """A run against the offline model on the true samples of the owner."""

    n: int
    max_error: float  # share of the offline max |F|
    p999: float
    ratio: float  # largest |F| published / offline max |F|
    first_force_s: float  # the first output after the first sample's receipt, s
    worst_level: int
    reported: bool  # a WARN or ERROR while it happened, with a counter
    offline_max: float

    def meets(self, max_error: float = 0.05, p999: float = 0.02) -> bool:
        """Return True if the error gates hold."""
        return self.n > 0 and self.max_error <= max_error and self.p999 <= p999

    def refused(self) -> bool:
        """Return True if it was reported and no force left the offline range."""
        return self.reported and self.ratio <= 1.05


def judge(run: NodeRun, owner: Messages, params: Optional[ModelParams] = None,
          ref=None) -> Judgement:
    """Judge every output at its model time against the offline model on the true samples."""
    keep = owner.kept & np.isfinite(owner.u)
    t, u = owner.true_ns[keep], owner.u[keep]
    if ref is None:
        ref = run_samples(params or ModelParams(), (t - t[0]) * 1e-9, u)
    scale = float(np.max(np.abs(ref['F_d'])))
    out = np.array([(o[0], o[1]) for o in run.outputs], dtype=float).reshape(-1, 2)
    tm = (out[:, 0] - t[0]) * 1e-9
    valid = (tm >= 0.0) & (tm <= (t[-1] - t[0]) * 1e-9)
    err = force_error(ref['t'], ref['F_d'], tm[valid], out[valid, 1],
                      (params or ModelParams()).dt) / scale
    levels = [h[1] for h in run.health]
    first = ((run.outputs[0][2] - run.first_receipt) * 1e-9 if run.outputs else math.inf)
    return Judgement(
        n=int(valid.sum()),
        max_error=float(err.max()) if err.size else math.inf,
        p999=float(np.percentile(err, 99.9)) if err.size else math.inf,
        ratio=float(np.max(np.abs(out[:, 1]))) / scale if len(out) else 0.0,
        first_force_s=first,
        worst_level=max(levels) if levels else 0,
        reported=bool(levels) and max(levels) >= WARN,
        offline_max=scale,
    )


def variant(pub: Publisher, **changes) -> Publisher:
    """Return ``pub`` with some fields changed."""
    return replace(pub, **changes)
