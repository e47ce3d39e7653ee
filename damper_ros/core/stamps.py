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
Sample times: when each displacement sample was taken, on the node's clock.

A force is only as right as the time of the sample it is stepped to, so every sample is
timed by what it says about itself, never by when the node happened to take it
(docs/SAMPLE_CLOCK.md has the algorithm, its proof sketch and the evidence):

* :class:`LowerHull` keeps the lower convex hull of a stream of points that lie on or
  above an unknown line (times plus one-sided delays) and gives the line of the
  linear-programming estimator (Moon, Skelly & Towsley, *Estimation and removal of clock
  skew from network delay measurements*, INFOCOM 1999): the line under every point with
  the least summed distance to them, the hull's support line at their mean abscissa.
* :class:`WriterStreams` tells the writers on one input apart by their publication
  sequence numbers (the message info of these rclpy wheels names no writer) and gives the
  input to its first writer.
* :class:`ClockTiming` is ``input_stamp: clock``: sample k of a writer that samples on
  a clock was taken at ``t(k) = a + b k``; the receipts and the source stamps lie on or
  above that line, so the hull of (k, receipt) recovers it on the node's own clock, and the
  hull of (k, source stamp) more nearly while those stamps are the node's clock.  Its
  state machine is
  WAITING -> FIRST -> LOCKED <-> SOURCE, with a re-synchronisation on a restart, a pause,
  a clock step or a new rate.
* :class:`StampTiming` is ``input_stamp: source`` and ``header``: the sample's own stamp,
  used as it is while its clock is the node's, else mapped onto the node's clock by the
  hull of (stamp, receipt); a stamp that cannot be true is refused.
* :class:`SampleTimes` is the policy of ``input_stamp``, built from these.

Times are integer nanoseconds throughout (exact at any epoch, 2^62 ns included: the hulls
hold int64 points, the rmw's type, and compare in 128 bits where compiled, ``_hull.c``); a
line's slope is a ratio of two integers.  No rclpy.
"""

from __future__ import annotations

from bisect import bisect_right
from collections import deque
from dataclasses import dataclass
import math
from typing import Any, Callable, NamedTuple, Optional

from .backend import reference_chosen

__all__ = [
    'ClockTiming',
    'Line',
    'LowerHull',
    'PythonHull',
    'Release',
    'SampleTimes',
    'STAMP_MODES',
    'StampState',
    'StampTiming',
    'Timing',
    'WriterStreams',
]

# -- constants, each with its reason ------------------------------------------------------

#: The span of stamps a hull keeps, ns.  Long against whatever keeps a rig's samples late
#: (a loaded machine: whole blocks late for up to seconds), which must stay shorter than
#: half of it to leave the line alone (see :meth:`LowerHull.line`); short against the rate
#: drift of a crystal (parts per million over minutes), which bends a longer envelope.
WINDOW_NS = 10_000_000_000
#: The most vertices a hull keeps.  The lower hull of n points with random delays has
#: O(log n) vertices (a few dozen for a window of 1e5 samples); a hull with more is a curved
#: envelope (a drifting rate), whose oldest part goes first.
MAX_VERTICES = 512
#: A sample later than this share of a period after its clock's line, arriving after a
#: silence longer than its period by as much, is held until later samples say why: from its
#: own stamp it is nearer the next sample's instant than its own, so whether it was sent late
#: (a backlog, a delay: on the clock) or taken late (a new phase after a pause) cannot be
#: told, and a wrong guess puts a velocity error of that size into the model.  A sample late
#: without a silence before it is a loaded publisher falling behind: on the clock at once.
LATE_SHARE = 0.5
#: The young clock holds its samples (the first is timed at once) until it has this
#: many, or FIRST_NS of them.  A rig beside a busy core is descheduled for milliseconds at a
#: time, so its stamps are late in clusters: 13 of a 1 kHz rig's first 16 stamps came
#: 0.3-1.8 ms late, and the line through those 16 had its period 6 % long (5.5 % of the
#: offline max|F| at the 16th sample, over DDS).  By 24 samples such a start has on-time
#: samples at both ends of its line: replayed, 10 of 10 captured loaded 1 kHz timer runs
#: meet the gates against 8 of 10, and no captured run gets worse by more than 0.2 % of
#: max|F|.  On a quiet rig the least delay is within microseconds of a long run's by then.
FIRST_SAMPLES = 24
#: ... or this span: the same clusters over fewer, slower samples.  At 100 Hz, 3 of a
#: loaded rig's first 5 stamps came 0.3-1.8 ms late; a line through the 9 samples of 80 ms
#: put 2 of 3 such captured runs within the gates (16.4 % and 21.6 % of max|F| before, with
#: 4 samples), none worse.  Shorter than the default input_timeout (0.1 s), which the held
#: samples keep fresh meanwhile (LiveStepper._fresh_ns).
FIRST_NS = 80_000_000
#: ... and while its newest samples come closer than this share of its line's period (the
#: median of their last three spacings), up to the stale bound: they are a catch-up run.  A
#: rig stalled after its first sample sends the samples of the stall tens of microseconds
#: apart (a fortieth of a period at 1 kHz); the line from the first sample to the run's
#: newest has a period several times the true one (measured over DDS: 5.7 ms at 1 kHz, the
#: run's samples placed up to 84 ms from their instants), and the run's end, where the rig
#: has caught up, is where the true period shows.  A regular writer's spacing is its period
#: within its jitter, one late sample moves two spacings, one each way (the median of three
#: keeps the period), and a wandering phase's spacings stay above a third of its period.
CATCH_UP_SPACING = 0.1
#: ... but never with fewer than this: the hull's edge under the mean of four points joins
#: the two inner ones, so one late sample at either end cannot tilt the line (of three,
#: a late newest one does).
FIRST_LEAST = 4
#: Held samples go on the clock after this many periods without a sample: the next sample
#: of a backlog or of a new phase is due within one, and silence after them tells of no new
#: phase (a late publisher may be late again).
HOLD_PERIODS = 2
#: A clock that starts again (a re-synchronisation) within this many samples of its last
#: start is no clock: a rig re-synchronises on a pause or a new rate, seconds apart; a
#: publisher whose phase wanders (samples taken when it gets round to it) every few samples.
#: Its samples are then timed by their source stamps (SOURCE) until the hull fed meanwhile,
#: never restarted, spans this many samples and is straight (BEND_SHARE).
REGULAR_SAMPLES = 64
#: SOURCE returns to the clock only after this many samples fit one: four times the
#: entry's span (a hysteresis; over 64 samples a wandering phase can keep half of them near
#: a line by chance, over 256 it rarely does).
RETURN_SAMPLES = 4 * REGULAR_SAMPLES
#: No sample clock has a period shorter than this (ns): a rate five times the fastest the
#: node is built for (10 kHz), and 2.5 times the 20 kHz its fault tests stream, whose stamps
#: come closer than 50 us for runs beside a busy core.  A line of stamps closer together is
#: a burst, not a clock: a loaded rig's catch-up after a stall at its start sends tens of
#: samples 15 us apart, and a young hull that starts inside it (after a re-synchronisation)
#: has only their line, which put samples taken 1 ms apart 15 us apart (forces of 220 times
#: the model's over DDS).  Such a line gives the clock no period: it waits for samples
#: beyond the burst, as before its second sample.
MIN_PERIOD_NS = 20_000
#: Straight: the hull's lower envelope within this share of a period of its line over the
#: middle half of its span (a rig's envelope is its least delays, straight to microseconds;
#: a wandering phase is a random walk that leaves it within a few dozen samples).
BEND_SHARE = 0.25
#: Receipts whose line's period is under this share of the source stamps' were received in
#: a burst (discovery, a stalled reader thread: microseconds apart where the stamps are a
#: period apart) and are no clock: the writer's line, mapped onto the node's clock, places
#: the samples until the receipts spread again, and SOURCE does not return meanwhile.  Stamps
#: a writer makes up, a step or a new rate of its clock keep the two within a small factor.
PERIOD_AGREE = 0.25
#: A stamp clock's rate against the node's: 1 within this share (a real oscillator is within
#: ppm, a rig 1 % fast is far out; a map steeper or flatter than this is receipts bunched).
RATE_SPREAD = 0.05
#: The young clock's samples (the first FIRST_SAMPLES) are placed by the writer's line when
#: the receipts' period is shorter than its own by more than this share, and its envelope is
#: straight: a burst at the start shortens the young receipts' line by its share of them.
YOUNG_AGREE = 0.1
#: A first stamp further behind its receipt than LINK_DELAY_NS is either a late first delivery
#: (a discovery, a repair: the deliveries after it come bunched, faster than they were
#: sampled) or a clock behind the node's (they come at the sampling rate): only the second
#: sample tells, so the first waits for it, at most this long, ns; then it is mapped.  The
#: first force's wait of ``input_stamp`` clock and source (``stream.FIRST_WAIT_NS``).  A
#: 100 Hz JointState whose first 28 samples came 282 ms late, at once (captured over DDS),
#: was taken for a clock 282 ms behind: the burst's forces sat at one model time, 78 % of the
#: offline max|F| off.
FIRST_WAIT_NS = 15_000_000
#: A stamp clock whose least delay to the node lies in [0, LINK_DELAY_NS] is the node's
#: clock (synchronised, or the same host): its stamps are used as they are.  No path on a
#: host or a LAN is this slow at its fastest, nor this much faster than its fastest seen, so
#: a least delay outside it, or a stamp this far below its map, is another clock or a step.
LINK_DELAY_NS = 10_000_000
#: The least transport delay seen (a receipt less its source stamp) is taken off the
#: receipts while the stamps are the node's clock and it is at most this: the transport and
#: the reader add it to every receipt (``sample_clock_least_delay_us``; BENCHMARKS.md's hil
#: table shows it per row), a few microseconds at 1 kHz but more than a model step at 100 Hz,
#: where the receiving thread sleeps between samples.  A least delay beyond it is a writer's
#: clock behind the node's, not a transport: the receipts alone place its samples.
TRANSPORT_NS = 500_000
#: The writer's line places the samples (its delays are the publisher's alone, the nearest
#: bound of the sampling instants) while its stamps are the node's clock: the least delay
#: within TRANSPORT_NS, and the stamps' map (never restarted, so a late run or a
#: re-synchronisation leaves it) tilted by at most this over its span, beyond what its
#: envelope bends.  The floor of receipt less stamp wanders by itself (the receiving
#: thread's wake-ups), so the bound sits well above a model step.  A writer whose clock
#: drifts from the node's passes it at its rate (1000 ppm: in 0.5 s), and from then on, for
#: good, the receipts place its samples; the switch relabels the times by at most this.
SAME_CLOCK_NS = 500_000
#: The map's tilt is judged again once its newest stamp is this far past the one judged
#: last: a clock drifting 1000 ppm tilts it by 5 us meanwhile, a twentieth of a model step,
#: and at 1 kHz four samples in five are placed without the judgement's cost.
TILT_EVERY_NS = 5_000_000
#: This many samples in a row that agree on a new clock are one: stamps off their map by
#: the same offset (within LINK_DELAY_NS), or held samples at one regular spacing (within
#: LATE_SHARE of a period) and one lateness (within BEND_SHARE: a loaded rig's late runs
#: spread their lateness by more, a new phase keeps the writer's own jitter).  One wild
#: stamp or two is a writer's fault or chance (5 % of a rig's samples late make three
#: agreeing late ones a 1e-5 event); three agreeing ones are a step of the clock, a new
#: phase or a new rate (held samples at one lateness: unless their values keep to the old
#: line, :meth:`ClockTiming._run_on_line`).
REMAP_AGREEING = 3
#: Held samples whose lateness falls at each sample, by more than this share of a period
#: over the run, are a publisher catching up (a loaded rig sends its late run faster than
#: the period), never a new phase, which keeps one lateness (the writer's jitter, tens of
#: microseconds, cannot fall twice in a row by this much); a faster clock needs no such
#: run: its samples come before the line.
CATCH_UP_SHARE = 0.05
#: Input is stale after input_timeout, or after this many periods of the publisher's
#: clock if that is longer: one sample lost and the next one late is not a stall.
STALE_PERIODS = 3
#: Writers kept apart at once; the least recent beyond this is forgotten.
MAX_WRITERS = 8
#: A sequence number this far beyond a writer's last continues no writer: a new one.
MAX_SEQUENCE_GAP = 1 << 20

#: What times a sample: the modes of ``input_stamp`` after ``auto`` is resolved.
STAMP_MODES = ('clock', 'source', 'header', 'receipt')


# -- lines and hulls -------------------------------------------------------------------------

class Line(NamedTuple):
    """``y = y0 + (x - x0) num / den``, on integers (y rounded to the nearest ns)."""

    x0: int
    y0: int
    num: int
    den: int

    def value(self, x: int) -> int:
        """Return y at ``x``, rounded half up (exact rational arithmetic)."""
        return self.y0 + ((x - self.x0) * self.num * 2 + self.den) // (2 * self.den)

    @property
    def slope(self) -> float:
        """Return the slope as a float (for reports and bounds)."""
        return self.num / self.den


class _HullReads:
    """What a hull tells from its edges: the envelope, its bend, the quarter points."""

    __slots__ = ()

    def envelope(self, x: int) -> int:
        """Return the hull's lower envelope at ``x`` (within the kept span), ns."""
        return self.edge_at(x).value(x)

    def bend(self, line: Line) -> int:
        """
        Return how far the envelope rises above ``line`` over the middle half of the span, ns.

        The hull is convex and the line supports it, so the rise is largest at the ends of
        that half: the quarter points.  The ends of the span are left out because the oldest
        and the newest point are vertices by their place, not by being low (either may be a
        late sample).
        """
        if len(self) < 3:
            return 0
        first, _, last = self.quarters()
        return max(self.envelope(first) - line.value(first),
                   self.envelope(last) - line.value(last))

    def quarters(self) -> tuple[int, int, int]:
        """Return the quarter points of the kept span: its middle half's ends and its middle."""
        span, x1 = self.span, self.last[0]
        x0, q = x1 - span, span // 4
        return x0 + q, (x0 + x1) // 2, x1 - q


class PythonHull(_HullReads):
    """
    The lower convex hull of points ``(x, y)`` arriving with increasing ``x``.

    Andrew's monotone chain, one point at a time (amortised O(1)).  Vertices older than
    ``window`` (in y) go from the left: dropping the leftmost vertex leaves exactly the hull
    of the points from the next vertex on.  :meth:`line` is the linear-programming line, the
    support line at the points' mean abscissa; :meth:`support` the lowest line of a given
    slope under all the points; :meth:`bend` how far the envelope leaves the line.

    The reference of the compiled hull (``_hull.c``, the same integers; :data:`LowerHull`
    is that one where it is built).
    """

    __slots__ = ('window', 'max_vertices', '_x', '_y', '_first_x', 'points', '_line')

    def __init__(self, window: int = WINDOW_NS, max_vertices: int = MAX_VERTICES) -> None:
        self.window, self.max_vertices = window, max_vertices
        self._x: list[int] = []
        self._y: list[int] = []
        self._first_x: Optional[int] = None  # the first point's x (the mean's left end)
        self.points = 0  # points added since the start
        self._line: Optional[Line] = None  # cached until the next change

    def __len__(self) -> int:
        return len(self._x)

    @property
    def last(self) -> tuple[int, int]:
        """Return the newest point."""
        return self._x[-1], self._y[-1]

    @property
    def span(self) -> int:
        """Return the x extent of the kept points."""
        return self._x[-1] - self._x[0] if self._x else 0

    def vertices(self) -> list[tuple[int, int]]:
        """Return the vertices, oldest first."""
        return list(zip(self._x, self._y))

    def add(self, x: int, y: int) -> None:
        """Add a point; ``x`` must exceed the newest point's (every sample's hot path)."""
        xs, ys = self._x, self._y
        n = len(xs)
        if n and x <= xs[-1]:
            raise ValueError(f'hull abscissa {x} not after {xs[-1]}')
        # the newest vertex goes while it lies on or above the segment from the one before
        # it to (x, y): the chain stays convex
        while n >= 2:
            x1, y1 = xs[-2], ys[-2]
            if (ys[-1] - y1) * (x - x1) < (y - y1) * (xs[-1] - x1):
                break
            xs.pop()
            ys.pop()
            n -= 1
        xs.append(x)
        ys.append(y)
        n += 1
        if self._first_x is None:
            self._first_x = x
        floor, drop = y - self.window, 0
        while n - drop > 2 and ys[drop + 1] < floor:
            drop += 1  # the next vertex is older than the window: this one is not needed
        if n - self.max_vertices > drop:
            drop = n - self.max_vertices
        if drop:
            del xs[:drop]
            del ys[:drop]
            self._first_x = xs[0]
        self.points += 1
        self._line = None

    def line(self) -> Optional[Line]:
        """
        Return the linear-programming line, or None with fewer than two vertices.

        The line under every point that minimises the summed heights of the points above it
        passes through the hull's edge over their mean abscissa (Moon et al. 1999); the
        points are taken as spread evenly from the first kept one to the newest; where the
        mean is a vertex, every slope between its two edges is optimal, and the line takes
        their mean (one jittered point of a young hull tilts a one-period edge).  A point
        above this line changes no vertex left of it (a vertex goes only if the new point is
        below the segment from its left neighbour), so late points cannot move the line
        while the edge under the mean lies left of them.
        """
        if self._line is None and len(self._x) >= 2:
            xs, ys = self._x, self._y
            mid2 = self._first_x + xs[-1]  # twice the mean abscissa
            j = bisect_right(xs, mid2 // 2)
            j = min(max(j, 1), len(xs) - 1)
            if mid2 % 2 == 0 and xs[j - 1] == mid2 // 2 and j >= 2:
                # the mean is a vertex: every slope between its two edges is optimal; the
                # mean of the two (a late newest point tilts one edge of a few points)
                a, b = ys[j - 1] - ys[j - 2], xs[j - 1] - xs[j - 2]
                c, d = ys[j] - ys[j - 1], xs[j] - xs[j - 1]
                self._line = Line(xs[j - 1], ys[j - 1], a * d + c * b, 2 * b * d)
            else:
                self._line = Line(xs[j - 1], ys[j - 1], ys[j] - ys[j - 1], xs[j] - xs[j - 1])
        return self._line

    def support(self, num: int, den: int) -> Line:
        """Return the lowest line of slope ``num / den`` under every kept point."""
        xs, ys = self._x, self._y
        lo, hi = 0, len(xs) - 1  # the vertex where the edges' slopes pass num / den
        while lo < hi:
            m = (lo + hi) // 2
            if (ys[m + 1] - ys[m]) * den < num * (xs[m + 1] - xs[m]):
                lo = m + 1
            else:
                hi = m
        return Line(xs[lo], ys[lo], num, den)

    def edge_at(self, x: int) -> Line:
        """Return the line of the hull's edge over ``x`` (the end edges beyond the span)."""
        xs, ys = self._x, self._y
        j = min(max(bisect_right(xs, x), 1), len(xs) - 1)
        return Line(xs[j - 1], ys[j - 1], ys[j] - ys[j - 1], xs[j] - xs[j - 1])


def _compiled() -> Any:
    """Return the compiled hull's module (``_hull.c``), or None if unbuilt or not wanted."""
    if reference_chosen():
        return None  # the Python reference throughout, as for the model's kernel
    try:
        from . import _hull  # noqa: PLC0415
    except ImportError:  # not built (no C compiler where the package was installed)
        return None
    return _hull


_HULL_C = _compiled()
#: ``Line.value`` in Python: the reference of the compiled one, which replaces it where
#: ``_hull.c`` is built (the same integers; test/test_stamps.py).
python_line_value = Line.value

if _HULL_C is not None:
    Line.value = _HULL_C.bind(Line)

    class CompiledHull(_HullReads, _HULL_C.Hull):
        """:class:`PythonHull` compiled (``_hull.c``): the same vertices, lines and integers."""

        __slots__ = ()

    #: The hull the sample clock uses: the compiled one where it is built, else the reference.
    LowerHull: type = CompiledHull
else:
    LowerHull = PythonHull


# -- writers on one input ----------------------------------------------------------------------

@dataclass
class _Writer:
    """One writer as its messages show it."""

    number: int  # 1 for the first writer seen, 2 for the next, ...
    first_seq: int
    first_stamp: int
    last_seq: int
    last_stamp: int  # its last source stamp (its own clock), or its last receipt
    last_receipt: int

    def predict(self, seq: int) -> float:
        """Return the stamp its average spacing since its first message predicts for ``seq``."""
        span = self.last_seq - self.first_seq
        spacing = (self.last_stamp - self.first_stamp) / span if span else 0.0
        return self.last_stamp + spacing * (seq - self.last_seq)


class WriterStreams:
    """
    The writers on one input, told apart by their publication sequence numbers.

    DDS numbers each writer's messages 1, 2, 3, ...; these rclpy wheels do not say which
    writer a message came from, so a message is given to the writer whose sequence it
    continues most nearly (its number above that writer's last, by the least, at most
    ``MAX_SEQUENCE_GAP``), and between writers numbered alike to the one whose stamps it fits
    best (its stamp nearest the one that writer's spacing predicts).
    A number that continues no writer starts a new one.  The first writer owns the input;
    ownership passes to the writer of a message only after ``timeout_ns`` of silence from
    the owner.  Gaps in the owner's sequence are its lost samples.  Two writers that
    publish the same sequence numbers at the same instants cannot be told apart this way.
    """

    def __init__(self) -> None:
        self.writers: list[_Writer] = []
        self.owner: Optional[_Writer] = None
        self.lost = 0  # the owner's lost samples
        self.foreign = 0  # messages refused as another writer's
        self.handovers = 0  # ownership passed after the owner's silence
        self._numbers = 0

    def owner_continues(self, seq: int, stamp: int, receipt: int) -> Optional[int]:
        """
        Take the owner's next message when it is the only writer: return its lost samples.

        None if another writer is known or ``seq`` continues no writer (then :meth:`take`
        decides).  What :meth:`take` would do for such a message, without weighing writers
        (every sample's hot path).
        """
        w = self.owner
        if w is None or len(self.writers) != 1 or not (
                w.last_seq < seq <= w.last_seq + MAX_SEQUENCE_GAP):
            return None
        gap = seq - w.last_seq - 1
        w.last_seq, w.last_stamp, w.last_receipt = seq, stamp, receipt
        self.lost += gap
        return gap

    def take(self, seq: int, stamp: int, receipt: int,
             timeout_ns: float) -> tuple[_Writer, int]:
        """Return the message's writer and the samples the owner lost just before it."""
        best, cost = None, (math.inf, math.inf)
        for w in self.writers:
            if w.last_seq < seq <= w.last_seq + MAX_SEQUENCE_GAP:
                # the nearest sequence first; equal ones (two writers numbered alike) by the
                # stamp that writer's spacing predicts
                c = (seq - w.last_seq, abs(stamp - w.predict(seq)))
                if c < cost or (c == cost and w is self.owner):
                    best, cost = w, c
        gap = 0
        if best is None:
            self._numbers += 1
            best = _Writer(self._numbers, seq, stamp, seq, stamp, receipt)
            self.writers.append(best)
            if len(self.writers) > MAX_WRITERS:
                old = min((w for w in self.writers if w is not self.owner),
                          key=lambda w: w.last_receipt)
                self.writers.remove(old)
        else:
            gap = seq - best.last_seq - 1
            best.last_seq, best.last_stamp = seq, stamp
        owner = self.owner
        if owner is None or (best is not owner and receipt - owner.last_receipt >= timeout_ns):
            if owner is not None:
                self.handovers += 1
            self.owner, owner, gap = best, best, 0
        best.last_receipt = receipt
        if best is not owner:
            self.foreign += 1
            return best, 0
        self.lost += gap
        return best, gap

    def describe(self, number: int) -> str:
        """Return a writer's name for a log line: its number and its sequence numbers."""
        for w in self.writers:
            if w.number == number:
                return f'writer #{w.number} (sequence number {w.last_seq})'
        return f'writer #{number}'


# -- what a timing policy hands back -----------------------------------------------------------

class Release(NamedTuple):
    """A sample with its time: ``shift_ns`` first relabels the times taken before it."""

    payload: Any
    t_ns: int
    shift_ns: int


class Timing(NamedTuple):
    """What a policy did with one sample: ``code``, the samples it releases, a relabel."""

    code: str  # 'timed', 'held', 'stamp' (refused: its stamp cannot be true)
    releases: list
    shift_ns: int = 0  # relabel the times taken so far by this first (a young clock's)


_REFUSED = Timing('stamp', [])


class StampState(NamedTuple):
    """What :class:`SampleTimes` reports for diagnostics."""

    mode: str  # the configured mode
    state: str  # the policy's state: waiting, first, locked, source, synced, mapped, receipt
    rate_hz: float  # the publisher's sample rate (0 when unknown)
    bend_ns: float  # how far the clock's envelope leaves its line (clock only)
    resyncs: int  # re-synchronisations: restarts, pauses, steps, new rates, new owners
    offset_ns: float  # the stamps' map: the node's time minus the stamp, at the last sample
    held: int  # samples waiting for the next one to tell their time
    last_transition: str  # the latest state change and its reason
    placed_by: str = '-'  # clock: what places the samples, 'source stamps' or 'receipts'
    least_delay_ns: float = 0.0  # clock: the least receipt minus source stamp taken off, ns

    @property
    def in_use(self) -> str:
        """Return what times the samples now: clock, source, header or receipt."""
        if self.mode == 'clock':
            return 'source' if self.state == 'source' else 'clock'
        return self.mode


LogFn = Callable[[int, str], None]
OK, WARN = 0, 1


def _quiet(level: int, message: str) -> None:
    pass


class _StateMachine:
    """A named state, each change logged once with its reason and kept for diagnostics."""

    def __init__(self, name: str, state: str, log: LogFn) -> None:
        self._name, self.state, self._log = name, state, log
        self.last_transition = f'{state} (start)'
        self.resyncs = 0

    def _enter(self, state: str, reason: str, level: int = OK) -> None:
        self.last_transition = f'{self.state} -> {state}: {reason}'
        self._log(level, f'{self._name}: {self.last_transition}')
        self.state = state


# -- the stamps' map onto the node's clock ------------------------------------------------------

class StampMap:
    """
    A stamp clock put on the node's.

    ``time = stamp`` while that clock is the node's (the least delay seen in [0,
    ``LINK_DELAY_NS``]), else the hull line of (stamp, receipt), which puts the least delay
    seen at zero (so no sample is timed after its receipt, and a drifting clock on another
    host is followed).  A clock found ahead (a receipt before its stamp) is not taken for
    the node's again; one that looked behind only because the first deliveries waited (a
    discovery burst) is, once a delivery shows a link's delay.  The map's slope is a clock's
    rate, within ``RATE_SPREAD`` of 1: a line of another slope (receipts bunched by a
    burst) is no map, and the lowest line of slope 1 under the points is used instead.
    """

    def __init__(self) -> None:
        self.hull = LowerHull()
        self.synced = True
        self.ahead = False  # a receipt came before its stamp: another clock, for good
        self.least: Optional[int] = None  # the least receipt minus stamp seen, ns

    def time(self, stamp: int) -> int:
        """Return the node-clock time of ``stamp`` (the hull must hold a point)."""
        if self.synced:
            return stamp
        line = self.hull.line()
        if line is None or _off_rate(line):
            x, y = self.hull.last
            line = self.hull.support(1, 1) if line is not None else Line(x, y, 1, 1)
        return line.value(stamp)

    def add(self, stamp: int, receipt: int) -> bool:
        """Add a point if its stamp is the newest; return True if the map changed to mapped."""
        h = self.hull
        if h.points and stamp <= h.last[0]:
            return False
        h.add(stamp, receipt)
        delay = receipt - stamp
        self.least = delay if self.least is None else min(self.least, delay)
        was = self.synced
        # the points themselves: no receipt before its stamp, a least delay a link can have
        self.ahead = self.ahead or delay < 0
        self.synced = not self.ahead and self.least <= LINK_DELAY_NS
        return was and not self.synced


# -- input_stamp: source and header ---------------------------------------------------------------

class StampTiming(_StateMachine):
    """
    ``input_stamp: source`` or ``header``: each sample at its own stamp, on the node's clock.

    States: ``waiting`` (no sample), ``first`` (with ``wait_first``, a first stamp beyond a
    link's delay behind its receipt waits for the second sample: a late delivery or a clock
    behind, :meth:`_second`), ``synced`` (the stamps' clock is the node's: used as they are),
    ``mapped`` (another clock, or one ahead of or behind the node's: mapped by
    :class:`StampMap`).  A stamp that would put its sample after its receipt (by more than
    ``LINK_DELAY_NS``) or older than the stale bound on arrival is refused and kept out of
    the map, unless it is a stalled writer's backlog (:meth:`_backlog`);
    ``REMAP_AGREEING`` such stamps in a row that agree with one another are a step of the
    writer's clock: the map is made again from them (a re-synchronisation).
    """

    def __init__(self, mode: str, log: LogFn = _quiet, wait_first: bool = True) -> None:
        super().__init__(f'input_stamp {mode}', 'waiting', log)
        self.wait_first = wait_first
        self.map = StampMap()
        self._odd: list[tuple[int, int]] = []  # refused (stamp, receipt) in a row
        self._last: Optional[tuple[int, int]] = None  # (stamp, time) of the last release
        self._catching: Optional[int] = None  # in a backlog: the last one's lateness, ns
        #: state ``first``: the first sample, far behind its receipt, waiting for the second
        self._first: Optional[tuple[int, int, Any]] = None  # (stamp, receipt, payload)

    def _timed(self, stamp: int, payload: Any, real_gap: bool = False) -> Timing:
        """
        Release a sample at its stamp's time, relabelling as the map moves.

        The stamps are sampling instants on their own clock: their spacing is right, and
        only the map places them; a change of the map relabels the times taken before
        (the model keeps the stamps' spacing), as the sample clock's line does.
        """
        t = self.map.time(stamp)
        shift = 0
        if self._last is not None and not real_gap:
            s0, t0 = self._last
            shift = self.map.time(s0) - t0
        self._last = (stamp, t)
        return Timing('timed', [Release(payload, t, shift)])

    def take(self, stamp: int, receipt: int, stale_ns: float, payload: Any) -> Timing:
        """Time one sample stamped ``stamp`` that arrived at ``receipt``."""
        if self.state == 'waiting':
            if self.wait_first and receipt - stamp > LINK_DELAY_NS:
                return self._wait_first(stamp, receipt, payload)
            return self._take_first(stamp, receipt, payload)
        if self.state == 'first':
            return self._second(stamp, receipt, stale_ns, payload)
        late = receipt - self.map.time(stamp)
        if not -LINK_DELAY_NS <= late <= stale_ns:
            if self._backlog(stamp, late, stale_ns):
                return self._timed(stamp, payload)
            self._odd.append((stamp, receipt))
            odd = self._odd[-REMAP_AGREEING:]
            offsets = [r - s for s, r in odd]
            if len(odd) == REMAP_AGREEING and max(offsets) - min(offsets) <= LINK_DELAY_NS:
                self._remap(odd, f'{REMAP_AGREEING} stamps in a row {late * -1e-6:+.3f} ms off '
                                 'the map that agree (a step of the clock)')
                return self._timed(stamp, payload, real_gap=True)
            return _REFUSED
        if self._catching is not None and LINK_DELAY_NS < late < self._catching:
            # a late start's deliveries catching up: at their stamps, out of the map
            self._catching = late
            return self._timed(stamp, payload)
        self._odd.clear()
        self._catching = None
        if self.map.add(stamp, receipt):
            self._enter('mapped', self._why('a stamp after its receipt or a least delay over '
                                            f'{LINK_DELAY_NS * 1e-6:g} ms'), WARN)
        elif self.state == 'mapped' and self.map.synced:
            self._enter('synced', self._why("a delivery at a link's delay (the first ones "
                                            'waited)'))
        return self._timed(stamp, payload)

    def _take_first(self, stamp: int, receipt: int, payload: Any) -> Timing:
        """Make the map from the first stamp and time it: synced, or mapped (WARN)."""
        self.map.add(stamp, receipt)
        self._enter('synced' if self.map.synced else 'mapped', self._why('the first stamp'),
                    OK if self.map.synced else WARN)
        return self._timed(stamp, payload, real_gap=True)

    def _wait_first(self, stamp: int, receipt: int, payload: Any) -> Timing:
        """Hold a first stamp far behind its receipt until the second sample tells why."""
        self._first = (stamp, receipt, payload)
        self._enter('first', f'the first stamp {(receipt - stamp) * 1e-6:.3f} ms behind its '
                             'receipt: a late delivery or a clock behind; the next sample tells')
        return Timing('held', [])

    def _second(self, stamp: int, receipt: int, stale_ns: float, payload: Any) -> Timing:
        """
        Decide the held first sample by the second, then time the second.

        Delivered faster than sampled (receipts closer than half the stamps' spacing), the
        first deliveries waited: the stamps are taken as they are (synced) and the catch-up
        stays out of the map until a delivery comes at a link's delay.  At the sampling rate,
        the clock is behind the node's: the map is made from the first stamp (mapped, WARN).
        """
        s1, r1, p1 = self._first
        if stamp <= s1:  # not after the first: refused, the first still waits
            return _REFUSED
        self._first = None
        if 2 * (receipt - r1) < stamp - s1:
            self._enter('synced', f'the next stamp came {(stamp - s1 - receipt + r1) * 1e-6:.3f}'
                                  ' ms sooner after its sampling: the first deliveries waited;'
                                  ' the stamps are on the node clock', WARN)
            self._catching = r1 - s1
            first = self._timed(s1, p1, real_gap=True)
        else:
            first = self._take_first(s1, r1, p1)
        then = self.take(stamp, receipt, stale_ns, payload)
        return Timing('timed', first.releases + then.releases)

    def poll(self, now: int) -> list:
        """Release a first sample that no second one followed within FIRST_WAIT_NS: mapped."""
        if self.state != 'first' or now - self._first[1] < FIRST_WAIT_NS:
            return []
        s1, r1, p1 = self._first
        self._first = None
        return self._take_first(s1, r1, p1).releases

    def _backlog(self, stamp: int, late: int, stale_ns: float) -> bool:
        """
        Return True if a stamp older than the stale bound on arrival is a stalled writer's backlog.

        It continues the stream (after the last sample taken, by at most the stale bound)
        and is less late on arrival than the backlog sample before it: a writer that stalled
        sends what it sampled meanwhile faster than it sampled it, so its lateness falls at
        each sample.  Timed by its stamp, each gets the model's force at its own time
        (late, but at a known time), where a refusal would lose the stretch.  A clock
        stepped back keeps one lateness: from its second sample on it goes the way of the
        refused stamps, and ``REMAP_AGREEING`` of them re-synchronise.  Backlog samples stay
        out of the map (they lie far above its line and tell nothing of it).
        """
        last, before = self._last, self._catching
        if (late <= stale_ns or last is None or not 0 < stamp - last[0] <= stale_ns
                or (before is not None and late >= before)):
            return False
        if before is None:
            self._log(WARN, f'{self._name}: a sample {late * 1e-6:.0f} ms old on arrival '
                            'continues the stream: the backlog of a stalled writer, timed by '
                            'its stamps')
        self._catching = late
        return True

    def _why(self, reason: str) -> str:
        if self.map.synced:
            return f'{reason}: the stamps are on the node clock'
        return (f'{reason}: the stamps are mapped onto the node clock '
                f'({self.offset_ns() * 1e-6:+.3f} ms)')

    def _remap(self, points: list[tuple[int, int]], reason: str) -> None:
        self.resyncs += 1
        self._catching = None
        self.map = StampMap()
        for s, r in points:
            self.map.add(s, r)
        self._odd.clear()
        self._enter('synced' if self.map.synced else 'mapped', 're-synchronised: ' + reason,
                    WARN)

    def restart(self, reason: str) -> None:
        """Start again at a new owner: its first sample is the next one taken."""
        self.map = StampMap()
        self._odd.clear()
        self._last = self._catching = self._first = None
        self._enter('waiting', reason, WARN)

    def offset_ns(self) -> float:
        """Return the map's offset at the newest stamp (node time minus stamp), ns."""
        if not self.map.hull.points:
            return 0.0
        x = self.map.hull.last[0]
        return float(self.map.time(x) - x)


# -- input_stamp: clock -----------------------------------------------------------------------

@dataclass
class _Held:
    """A late sample waiting for later ones."""

    seq: int
    receipt: int
    source: Optional[int]
    sent: int  # its time on the writer's side: the source stamp, or the receipt without one
    late: int  # that time above the writer's line, ns
    payload: Any


class _Clock:
    """
    A sample clock ``t(k) = a + b k`` under the (k, time) points: a hull and its line.

    ``fixed`` fixes b (``input_rate``).  After a re-synchronisation the old period is the
    prior: the line keeps that slope through the new points until they tell their own
    (the new hull spans as far as the old one did) or contradict it (its own line leaves the
    prior's by more than BEND_SHARE of a period over its span: a new rate).
    """

    def __init__(self, fixed: Optional[tuple[int, int]]) -> None:
        self.fixed = fixed
        self.hull = LowerHull()
        self._prior: Optional[tuple[int, int]] = None
        self._prior_span = 0
        #: the clock's line, or None before two points unless the slope is known; and b, ns
        #: per sample (None while unknown or under MIN_PERIOD_NS).  Read many times per sample:
        #: made again at each change of the points or the prior, not at each read.
        self.line: Optional[Line] = None
        self.period: Optional[float] = None

    @property
    def prior(self) -> Optional[tuple[int, int]]:
        """Return the slope kept from before a re-synchronisation, (num, den), or None."""
        return self._prior

    @prior.setter
    def prior(self, slope: Optional[tuple[int, int]]) -> None:
        self._prior = slope
        self._refresh()

    def _refresh(self) -> None:
        h, slope = self.hull, self.fixed or self._prior
        if not h.points:
            line = None
        else:
            line = h.support(*slope) if slope is not None else h.line()
        if line is self.line and line is not None:
            return  # the hull's cached line: the period is the one it gave
        self.line = line
        self.period = (line.slope if line is not None and line.num >= MIN_PERIOD_NS * line.den
                       else None)

    def add(self, k: int, y: int, catching_up: bool = False) -> None:
        """
        Add a point (and give up a prior the points now tell better or contradict).

        ``catching_up``: the point lies above the writer's long line, so a line through it
        that is steeper down than the prior (a shorter period) is a late run catching up,
        which no faster clock explains (delays only add): the prior stays.
        """
        self.hull.add(k, y)
        prior = self._prior
        own = self.hull.line() if prior is not None else None
        if own is not None and not (catching_up and own.slope < prior[0] / prior[1]):
            if (self.contradicts(own, self.hull.span)
                    or self.hull.span >= self._prior_span):
                self._prior = None
        self._refresh()

    def contradicts(self, line: Line, span: int) -> bool:
        """
        Return True if ``line`` leaves the prior's slope by over BEND_SHARE of a period.

        Over ``span`` samples (a new rate, or a prior that was never the clock's).
        """
        prior = self._prior
        if prior is None:
            return False
        slope = prior[0] / prior[1]
        return abs(line.slope - slope) * span > BEND_SHARE * slope

    def restart(self, k: int, y: int) -> None:
        """Start a new hull at (k, y), keeping the period as the prior."""
        line = self.line
        if self.fixed is None and line is not None and line.num > 0:
            if self._prior is None:
                self._prior_span = self.hull.span
            self._prior = (line.num, line.den)
        self.hull = LowerHull()
        self.hull.add(k, y)
        self._refresh()


class ClockTiming(_StateMachine):
    """
    ``input_stamp: clock``: the writer's sample clock, recovered on the node's clock.

    A rig controller takes sample k at ``t(k) = a + b k``; whatever delays its publication
    and delivery only adds, so its stamps lie on or above that line, and the lower hull of
    the (k, stamp) points gives it back (:meth:`LowerHull.line`).  Two clocks are kept on
    the same sequence numbers:

    * the *receipt* clock, on the (k, receipt) points: the line on the node's own clock,
      whatever the writer's clock does;
    * the *writer's* clock, on the (k, source stamp) points: the writer's side alone, whose
      delays are its publication's (microseconds for a rig; the receipts add the transport,
      tens of microseconds at 1 kHz, more than a model step at 100 Hz), which decides what a
      late sample is.  Without source stamps the receipts serve for both.

    Sample k's time is the writer's line at k while its stamps are the node's clock
    (:meth:`_writer_places`), else the receipts' line less the least transport delay
    (:meth:`lead`).

    States and transitions (one method each, each logged once and kept for diagnostics):

    * ``waiting`` -> ``first`` (:meth:`_first`): the first sample, timed at once at its
      own stamp (the model starts at rest there; its force waits for the samples after it:
      ``stream.FIRST_WAIT_NS``).
    * ``first`` -> ``locked`` (:meth:`_lock`): the young clock holds its samples until it
      has ``FIRST_SAMPLES`` of them or ``FIRST_NS`` (at least ``FIRST_LEAST``), relabelling
      the first one as its line forms; then they are released on the line.  While locked,
      sample k's time is the clock's line at k, and any change of the line relabels the
      times taken before (``Release.shift_ns``): the model always sees the clock's spacing
      b, never a jump in it.
    * re-synchronisation (:meth:`_resync`): a restarted sequence, a new owner, held samples
      that agree on a new phase or rate (a pause, a step of a clock), or a sample earlier
      than the writer's line by more than ``LATE_SHARE`` of a period (delays only add: the
      line is too high; :meth:`_rephase`).  Both hulls start again at the sample, with the
      old periods as their slopes until the new points tell others.
    * ``locked`` -> ``source`` (:meth:`_to_source`): a second re-synchronisation within
      ``REGULAR_SAMPLES``: the phase wanders, no clock holds; samples are timed by their
      source stamps, mapped by :class:`StampMap`.  Back (:meth:`_lock`) once the writer's
      hull, fed meanwhile and never restarted, spans ``REGULAR_SAMPLES`` and is straight.

    Holds (``LATE_SHARE``): a sample late on the writer's side after a silence on it is
    held; the first later sample near the line shows the run was sent late (a backlog, a
    delay) and puts it on the clock; ``REMAP_AGREEING`` of them at one regular spacing and
    lateness are a new phase or rate (a re-synchronisation at the first); after
    ``HOLD_PERIODS`` periods without a sample they go on the clock, and once held longer
    than the stale bound they re-synchronise.  ``rate_hz`` fixes b.
    """

    def __init__(self, rate_hz: float = 0.0, log: LogFn = _quiet) -> None:
        super().__init__('input_stamp clock', 'waiting', log)
        fixed = _ratio(1e9 / rate_hz) if rate_hz > 0 else None
        self.fixed = fixed
        self.recv = _Clock(fixed)  # (k, receipt): the node's clock
        self.sent = _Clock(fixed)  # (k, source stamp): the writer's side
        self.stamps = StampMap()
        self.held: list[_Held] = []
        # the last release: (k, time, source stamp, receipt)
        self._last: Optional[tuple[int, int, Optional[int], int]] = None
        self._recent: deque = deque(maxlen=2)  # (k, payload) of the last two releases
        self._seen: Optional[tuple] = None  # the last sample taken: (k, sent, receipt)
        self._by_source = False  # the writer's side from source stamps (else receipts)
        self._started: Optional[int] = None  # the sequence number of the last start
        self._first_receipt = 0
        self.bend_ns = 0
        self._near = [0, 0]  # in SOURCE: samples seen since the hull started, near its line
        self._releasing_young = False  # the young clock's samples are being placed
        # restarted by no re-synchronisation but a pause's: the evidence that the phase
        # wanders; the clocks' own hulls until the next re-synchronisation parts them
        self._long: Optional[tuple[LowerHull, LowerHull]] = None
        self._after_pause = False  # the long hulls started again at a pause
        self._drifts = False  # the source stamps were seen to drift from the receipts
        self._tilt_judged: Optional[int] = None  # the map's newest stamp when judged
        self._placed = 'receipts'  # what placed the last sample (diagnostics)

    # -- the clock's line ----------------------------------------------------------------
    def line(self) -> Optional[Line]:
        """Return the clock's line on the node's clock (None before two samples)."""
        return self.recv.line

    @property
    def period(self) -> Optional[float]:
        """Return the clock's period on the node's clock, ns per sample."""
        return self.recv.period

    @property
    def hull(self) -> LowerHull:
        """Return the hull of the receipts."""
        return self.recv.hull

    def _writer(self) -> _Clock:
        return self.sent if self._by_source else self.recv

    def _add(self, seq: int, receipt: int, sent: int) -> None:
        # only a prior can be kept: without one (most samples) the long line is not read
        catching_up = False
        if self.recv.prior is not None or self.sent.prior is not None:
            self._correct_priors()
            catching_up = self._above_long_line(seq, sent)
        self.recv.add(seq, receipt, catching_up)
        if self._by_source:
            self.sent.add(seq, sent, catching_up)
        self._add_long(seq, receipt, sent)

    def _correct_priors(self) -> None:
        """
        Give each clock whose long line contradicts its prior that line's slope instead.

        A prior is the period of the hull before a re-synchronisation, which may be a young
        clock's line tilted by a loaded start (its samples ever later: a period a few per
        cent long).  The long hull holds every sample since, so its slope is the evidence
        over the longer span: kept on, a wrong prior would stretch or squeeze the time axis
        (every velocity off by its share), and given up, it would leave a catch-up burst's
        own line to place the samples.
        """
        for clock, hull in ((self.recv, self._long_recv), (self.sent, self._long_sent)):
            if clock.prior is None:
                continue
            line = hull.line()
            if line is not None and line.num > 0 and clock.contradicts(line, hull.span):
                clock.prior = (line.num, line.den)

    def _above_long_line(self, seq: int, sent: int) -> bool:
        """
        Return True if sample ``seq`` is no earlier than the writer's long line allows.

        The long hull is never restarted, so after a re-synchronisation on a late run its
        line is still the clock's: samples above it were sent late, and a run of them whose
        spacing is shorter than the period is a publisher catching up (a loaded rig, a
        blocked write), not a faster clock, which only samples below it can show.
        """
        hull = self._long_sent if self._by_source else self._long_recv
        line = hull.line()
        if line is None or line.num <= 0:
            return False
        return sent - line.value(seq) > -LATE_SHARE * line.slope

    @property
    def _long_recv(self) -> LowerHull:
        return self._long[0] if self._long is not None else self.recv.hull

    @property
    def _long_sent(self) -> LowerHull:
        return self._long[1] if self._long is not None else self.sent.hull

    def _add_long(self, seq: int, receipt: int, sent: int) -> None:
        if self._long is None:
            return  # the clocks' hulls took the point
        recv, writer = self._long
        if not recv.points or seq > recv.last[0]:
            recv.add(seq, receipt)
            if self._by_source:
                writer.add(seq, sent)

    def _wanders(self) -> bool:
        """
        Return True if the phase wanders: both long hulls bend beyond ``BEND_SHARE``.

        The long hulls see every sample the clock takes and no re-synchronisation but a
        pause's restarts them, so late runs (above them) leave them straight, and only
        sampling instants that leave any regular clock bend them: on the writer's side and
        on the receipts alike (stamps the writer makes up bend its side alone).  Long
        hulls started again at a pause tell only once they hold REGULAR_SAMPLES points: a
        rig's first samples after a pause come late by less and less, and a hull of a few
        of them bends by that.
        """
        for hull in (self._long_sent, self._long_recv):
            line = hull.line()
            if ((self._after_pause and hull.points < REGULAR_SAMPLES) or line is None
                    or line.num <= 0 or hull.bend(line) <= BEND_SHARE * line.slope):
                return False
        return True

    def _disagree(self, young: bool = False) -> Optional[str]:
        """
        Return why the receipts are no clock, or None: bunched under the stamps' line.

        The receipts' period under ``PERIOD_AGREE`` of the writer's: the samples were
        received in a burst.  (Stamps the writer makes up, a step or a new rate of its clock
        keep the two within a small factor of each other; a burst puts them orders apart.)
        For the young clock's own samples, which a burst at the start dominates, ``young``:
        apart by more than ``YOUNG_AGREE`` while the writer's envelope is straight.
        """
        if not self._by_source:
            return None
        mine, theirs = self.recv.period, self.sent.period
        if mine is None or theirs is None:
            return None
        if young:
            line = self.sent.line
            if (mine >= (1 - YOUNG_AGREE) * theirs
                    or self.sent.hull.bend(line) > BEND_SHARE * theirs):
                return None
        elif mine >= PERIOD_AGREE * theirs:
            return None
        return (f'the receipts come {mine * 1e-3:.1f} us apart, the source stamps '
                f'{theirs * 1e-3:.1f} us: a burst of deliveries')

    # -- one sample ------------------------------------------------------------------------
    def take(self, seq: int, receipt: int, source: Optional[int], payload: Any,
             stale_ns: float = math.inf) -> Timing:
        """Time sample ``seq`` that arrived at ``receipt`` (its source stamp, if any)."""
        if source is not None:
            self.stamps.add(source, receipt)
        releases: list = []
        if self.state == 'waiting':
            self._by_source = source is not None
            self._first(seq, receipt, source)
            # one sample, no line: its source stamp, if the stamps are the node's clock (it
            # carries the publish delay only) or the stamp is within the stale bound before
            # the receipt (a first delivery that waited: the model starts at rest, so a time
            # too early costs nothing, one too late labels F = 0 where the rod has moved),
            # else its receipt; the young line relabels it
            first = (source if source is not None and (
                self.stamps.synced or 0 <= receipt - source <= stale_ns) else receipt)
            return self._release(payload, seq, first, source, releases, real_gap=True)
        sent = source if self._by_source and source is not None else receipt
        seen, self._seen = self._seen, (seq, sent, receipt)
        if seq <= (self.held[-1].seq if self.held else self.recv.hull.last[0]):
            if self.state == 'first':
                self.held.clear()
            else:
                self._release_held(releases)
            self._resync('the sequence restarted', seq, receipt, sent)
            return self._release(payload, seq, receipt, source, releases, real_gap=True)
        writer = self._writer()
        if self.state == 'source' and (writer.period is None or self.recv.period is None):
            self._add(seq, receipt, sent)  # timed by its stamp; the hulls grow a slope again
            return self._release(payload, seq, receipt, source, releases)
        if self.state == 'first' or writer.period is None or self.recv.period is None:
            if self.state != 'first':
                self._enter('first', 'the clock lost its slope')
            return self._young(seq, receipt, source, sent, payload, releases, stale_ns)
        # each side's lateness against its own line, in its own share of a period: a
        # sample sent late is received late, so a true lateness shows on both sides (a
        # transport delay on the receipts alone, a stamp the writer makes up on its alone)
        period = writer.period
        late = sent - writer.line.value(seq)
        late_r = receipt - self.recv.line.value(seq)
        bound, bound_r = LATE_SHARE * period, LATE_SHARE * self.recv.period
        if late < -bound and late_r < -bound_r:  # delays only add: the lines are too high
            self._release_held(releases)
            self._rephase(f'a sample {-late * 1e-6:.3f} ms before its clock line', seq,
                          receipt, sent)
            return self._release(payload, seq, receipt, source, releases)
        on_time = late <= bound or late_r <= bound_r
        if self.state == 'source':
            self._near[0] += 1
            self._near[1] += late <= BEND_SHARE * period
        if self.held:
            if on_time:  # the run was sent late: it goes on the clock with this line
                self._add(seq, receipt, sent)
                self._release_held(releases)
                self._judge_bend()
                return self._release(payload, seq, receipt, source, releases)
            self.held.append(_Held(seq, receipt, source, sent, late, payload))
            self._decide_held(releases, period, stale_ns)
            return Timing('timed' if releases else 'held', releases)
        if self.state == 'locked' and not on_time and seen is not None and (
                sent - seen[1] > (seq - seen[0] + LATE_SHARE) * period
                and receipt - seen[2] > (seq - seen[0] + LATE_SHARE) * self.recv.period):
            self.held.append(_Held(seq, receipt, source, sent, late, payload))
            return Timing('held', releases)
        self._add(seq, receipt, sent)
        self._judge_bend()
        return self._release(payload, seq, receipt, source, releases)

    def _young(self, seq: int, receipt: int, source: Optional[int], sent: int, payload: Any,
               releases: list, stale_ns: float) -> Timing:
        """
        Hold the young clock's samples for its line (the first one is already out).

        A line through few points cannot tell which of them is off the clock (a late first
        sample with the second bunched behind it gives a period of a fraction of the true
        one); the lower hull of ``FIRST_LEAST`` skips one late end point, and by
        ``FIRST_SAMPLES`` the least delay is found to microseconds.  Meanwhile the first
        sample is relabelled by the young line (``Timing.shift_ns``).  Samples that give no
        period (:data:`MIN_PERIOD_NS`) for the stale bound are no clock's (SOURCE).
        """
        self._add(seq, receipt, sent)
        young = ((self.recv.hull.points < FIRST_SAMPLES
                  and receipt - self._first_receipt < FIRST_NS)
                 or (receipt - self._first_receipt <= stale_ns
                     and not self._periodless() and self._catching_up(seq, sent)))
        if self.recv.hull.points < FIRST_LEAST or self._periodless() or young:
            self.held.append(_Held(seq, receipt, source, sent, 0, payload))
            if self._periodless() and receipt - self.held[0].receipt > stale_ns:
                self._release_periodless(releases)
                return Timing('timed', releases)
            return Timing('held', releases, self._follow_line(receipt, source))
        writer = self._writer()
        self.bend_ns = writer.hull.bend(writer.line)
        bent_r = self.recv.hull.bend(self.recv.line) > BEND_SHARE * self.recv.period
        # a wandering phase bends both envelopes, and leaves most samples off the line;
        # stamps the writer makes up bend its alone; a loaded rig's late runs bend them
        # where they cover a quarter point, with most samples still on the line
        if (self._by_source and bent_r and self.bend_ns > BEND_SHARE * writer.period
                and not self._mostly_on_line(writer, seq, sent)
                and not self._smoother_on_line(
                    writer, [(h.seq, h.sent, h.payload) for h in self.held]
                    + [(seq, sent, payload)])):
            self._to_source(f'the first {writer.hull.points} samples bend '
                            f'{self.bend_ns * 1e-3:.0f} us from their line')
        else:
            self._lock(f'{self.recv.hull.points} samples make a line')
        self._releasing_young = True
        try:
            self._release_young(releases)
            return self._release(payload, seq, receipt, source, releases)
        finally:
            self._releasing_young = False

    def _catching_up(self, seq: int, sent: int) -> bool:
        """Return True if the newest young samples come faster than the line (CATCH_UP_SPACING)."""
        points = [(h.seq, h.sent) for h in self.held[-3:]] + [(seq, sent)]
        if len(points) < 4:
            return False
        spacings = sorted((b[1] - a[1]) / (b[0] - a[0]) for a, b in zip(points, points[1:]))
        return spacings[1] < CATCH_UP_SPACING * self._writer().period

    def _mostly_on_line(self, writer: _Clock, seq: int, sent: int) -> bool:
        """Return True if half the young samples lie within BEND_SHARE of the writer's line."""
        line, tol = writer.line, BEND_SHARE * writer.period
        points = [(h.seq, h.sent) for h in self.held] + [(seq, sent)]
        near = sum(1 for k, y in points if y - line.value(k) <= tol)
        return 2 * near >= len(points)

    @staticmethod
    def _smoother_on_line(writer: _Clock, points: list) -> bool:
        """
        Return True if the values of ``points`` move more smoothly on the line than at stamps.

        ``points``: (k, the writer-side stamp, payload) of consecutive samples.  A rig that
        samples on its clock and publishes late keeps its values at the line's instants:
        a loaded start's catch-up bursts put values a period apart on stamps microseconds
        apart (the velocity at the stamps jumps by orders of magnitude: forces of eight
        times the model's when a young clock took them for a wandering phase), a late run
        at one lateness puts the gap before it a lateness longer (a one-tick dip when the
        clock re-synchronised on it).  A publisher whose phase wanders, or that starts a new
        phase, took each value when it stamped it, so on the line its velocity jumps
        instead.  The velocity's total variation under each timing tells them apart (a
        piston's acceleration is bounded); payloads that are no displacements (m, or one
        per joint) tell nothing (False).
        """
        line = writer.line
        return _smoother([line.value(k) for k, _, _ in points], [y for _, y, _ in points],
                         [p for _, _, p in points])

    def _follow_line(self, receipt: int, source: Optional[int]) -> int:
        """
        Return the relabel that brings the first sample earlier, to the young line.

        Its stamp, the young line and each later sample's receipt less the writer's spacing
        since the first (``receipt - (source - s0)``: that sample was taken that long after
        the first, and received after it was taken) are all upper bounds of its instant
        (delays only add): the earliest is the nearest; the lock relabels it to the line.
        The third tells a first delivery that waited: its stamp further behind its receipt
        than the stale bound is timed at its receipt (it may be another host's clock), and
        the samples bunched behind it, spaced by the writer and received together, show it
        was taken that much earlier (a delivery that waited for a discovery).
        A writer's clock at another offset moves none of these bounds.
        """
        line, last = self.recv.line, self._last
        if last is None:
            return 0
        k0, t0, s0, r0 = last
        bound = t0
        if line is not None and line.num > 0:
            bound = min(bound, line.value(k0))
        if self._by_source and s0 is not None and source is not None:
            bound = min(bound, receipt - (source - s0))
        shift = bound - t0
        self._last = (k0, bound, s0, r0)
        return shift

    def _periodless(self) -> bool:
        """Return True while the receipts' or the writer's line gives no period."""
        return self.recv.period is None or self._writer().period is None

    def _release_periodless(self, releases: list) -> None:
        """Time the young clock's held samples by their stamps: they give it no period."""
        held = self.held
        self._to_source(f'{len(held)} samples in '
                        f'{(held[-1].receipt - held[0].receipt) * 1e-6:.0f} ms give no period '
                        f'of {MIN_PERIOD_NS * 1e-3:.0f} us or more')
        self._release_young(releases)

    def _release_young(self, releases: list) -> None:
        held, self.held = self.held, []
        for h in held:
            self._release(h.payload, h.seq, h.receipt, h.source, releases)

    def poll(self, now: int, stale_ns: float = math.inf) -> list:
        """
        Decide held samples after ``HOLD_PERIODS`` periods without a sample.

        They go on the clock (they were sent late), unless they follow a pause: then they
        start the new phase (:meth:`_resync_at_held`) once they tell it as a sample would
        (:meth:`_new_phase`; a bunched backlog waits for the samples after it), or after
        the stale bound (the line of a hull of one or two points is tilted by the next late
        sample: a rig's first samples after a pause come late by up to milliseconds).  A
        young clock's period is not yet known: it waits for its line up to the stale bound,
        then releases on the line of the samples so far, or by their stamps (SOURCE) if they
        give it no period.
        """
        if not self.held:
            return []
        releases: list = []
        if self.state == 'first':
            if now - self.held[-1].receipt < stale_ns:
                return releases
            if self._periodless():
                self._release_periodless(releases)
                return releases
            self._lock('the samples so far make a line (no more came)')
            self._releasing_young = True
            try:
                self._release_young(releases)
            finally:
                self._releasing_young = False
            return releases
        if now - self.held[-1].receipt < HOLD_PERIODS * (self.period or 0.0):
            return []
        if self._paused(stale_ns):  # after a pause they are the new phase, not the old clock's
            period = self._writer().period
            if ((period is not None and self._new_phase(period, stale_ns))
                    or now - self.held[-1].receipt >= stale_ns):
                self._resync_at_held(releases, len(self.held), stale_ns)
            return releases
        self._release_held(releases)  # no sample after them tells of a new phase: the clock
        return releases

    def _decide_held(self, releases: list, period: float, stale_ns: float) -> None:
        """
        After a late sample joined the held ones: a new phase, a wait, or the stale bound.

        Held samples that agree on a new phase start it (:meth:`_new_phase`); held past the
        stale bound, they start the new phase if they follow a pause (as the poll would take
        them), else the clock starts again at the newest (:meth:`_resync_after_wait`).
        """
        agreeing = self._new_phase(period, stale_ns)
        if agreeing:
            self._resync_at_held(releases, agreeing, stale_ns)
        elif self.held[-1].receipt - self.held[0].receipt > stale_ns:
            if self._paused(stale_ns):
                self._resync_at_held(releases, len(self.held), stale_ns)
            else:
                self._resync_after_wait(releases)

    def _new_phase(self, period: float, stale_ns: float) -> int:
        """
        Return how many of the last held samples agree on a new phase or rate (0: none).

        After a pause (:meth:`_paused`) a run at one spacing is the new phase even if its
        lateness falls (a rig's first samples after a pause come late by less and less),
        and so are ``2 * REMAP_AGREEING`` held samples at the clock's rate
        (:meth:`_keeps_rate`) whose jitter no three share: a publisher catching up would
        need thousands of samples to make up a lateness beyond the stale bound.  Held on,
        the samples went on the old clock, the pause's length before their instants (a
        velocity spike), or waited for the stale bound with long hulls across the pause.
        A hull of three of them can have two late ends, whose tilted line gives up the
        prior period.
        """
        held = self.held
        if len(held) < REMAP_AGREEING:
            return False
        tol = LATE_SHARE * period

        def regular(run: list) -> Optional[list]:
            spacings = [(b.sent - a.sent) / (b.seq - a.seq) for a, b in zip(run, run[1:])]
            bunched = min(spacings) < (1 - LATE_SHARE) * period  # a backlog goes out at once
            return None if bunched or max(spacings) - min(spacings) > tol else spacings

        run = held[-REMAP_AGREEING:]
        spacings = regular(run)
        if spacings is None:
            # after a pause, held samples at the clock's rate whose jitter no three share: a
            # hull of twice REMAP_AGREEING of them lies on its lowest, not on a late end
            paused_run = (len(held) >= 2 * REMAP_AGREEING and self._paused(stale_ns)
                          and self._keeps_rate(period))
            return len(held) if paused_run else 0
        if _catches_up([h.late for h in run], period) and not self._paused(stale_ns):
            return 0
        if max(h.late for h in run) - min(h.late for h in run) <= BEND_SHARE * period:
            # one lateness: a new phase, unless the values say the run was sent late
            return 0 if self._run_on_line(REMAP_AGREEING) else REMAP_AGREEING
        # a slower rate (the lateness grows) must show itself over twice the samples: a
        # publisher catching up can space three late samples alike by chance
        longer = held[-2 * REMAP_AGREEING:]
        slower = (len(longer) == 2 * REMAP_AGREEING and min(spacings) > (1 + LATE_SHARE) * period
                  and regular(longer) is not None)
        return len(longer) if slower else 0

    def _run_on_line(self, agreeing: int) -> bool:
        """
        Return True if the held samples' values keep to the clock's line, not to their run's.

        Two timings of the two samples released last and every held one, both free of
        publish jitter: the clock's line throughout, or the held ones on the line of the
        ``agreeing`` run that ends them (from its first stamp at its own spacing, as a
        re-synchronisation would start it).  A late run at one lateness is smooth on the
        clock's line and jumps where it joins its own; a new phase is smooth on its own
        line and jumps on the clock's.  The smoother one wins; a tie (a rod at rest) leaves
        the stamps to decide.  (A slower rate is not judged so: its first samples are
        released on the clock before they fall behind it, so no timing of them is clean.)
        """
        held, before = self.held, self._recent
        if len(before) < 2 or before[-1][0] >= held[0].seq:
            return False
        line, run = self._writer().line, held[-agreeing:]
        first = run[0]
        spacing = (run[-1].sent - first.sent) / (run[-1].seq - first.seq)
        on_clock = [line.value(k) for k, _ in before]
        own = on_clock + [first.sent + (h.seq - first.seq) * spacing for h in held]
        on_clock += [line.value(h.seq) for h in held]
        return _smoother(on_clock, own, [p for _, p in before] + [h.payload for h in held])

    def _release_held(self, releases: list) -> None:
        """
        Put the held samples on the clock: they were sent late.

        They stay out of the hulls: they lie above the lines and tell nothing of them (a
        young hull would tilt towards them).
        """
        held, self.held = self.held, []
        for h in held:
            self._release(h.payload, h.seq, h.receipt, h.source, releases)

    def _resync_at_held(self, releases: list, agreeing: int, stale_ns: float) -> None:
        """
        Start the clock again at the ``agreeing`` held samples that end the run.

        The held samples before them were late on the old clock (a backlog before the new
        phase) and go on it; the agreeing ones are the new hull's first points.  After a
        pause (:meth:`_paused`) every held sample is the new phase's: all are the new hull's
        first points, so the lowest of them places the phase (a rig's first samples after
        a pause come late, some by milliseconds; on the old clock they would be timed the
        pause's length before their instants), and the re-synchronisation is a pause's
        (:meth:`_resync`).
        """
        pause = self._paused(stale_ns)
        cut = 0 if pause else len(self.held) - agreeing
        before, run = self.held[:cut], self.held[cut:]
        self.held = before
        self._release_held(releases)
        first, last = run[0], run[-1]
        if pause:
            reason = (f'{len(run)} samples after a silence of '
                      f'{(first.receipt - self._last[3]) * 1e-6:.0f} ms: a pause')
        else:
            spacing = (last.sent - first.sent) / (last.seq - first.seq)
            reason = (f'{len(run)} samples {first.late * 1e-6:.3f} ms late at one spacing '
                      f'({spacing * 1e-6:.3f} ms): a pause, a new phase or a new rate')
        self._resync(reason, first.seq, first.receipt, first.sent, pause)
        for h in run[1:]:
            self._add(h.seq, h.receipt, h.sent)
        self._release(first.payload, first.seq, first.receipt, first.source, releases,
                      real_gap=True)
        for h in run[1:]:
            self._release(h.payload, h.seq, h.receipt, h.source, releases)

    def _keeps_rate(self, period: float) -> bool:
        """
        Return True if the held samples came at the clock's rate on average, not bunched.

        Their mean spacing (first to newest held) is at least ``1 - LATE_SHARE`` periods.  A
        stalled writer's backlog after a silence goes out faster than the period (bunched:
        it is the old clock's samples); a rig's samples after a pause keep its period
        between their jitters.
        """
        held = self.held
        if len(held) < 2:
            return False
        first, last = held[0], held[-1]
        return last.sent - first.sent >= (1 - LATE_SHARE) * period * (last.seq - first.seq)

    def _paused(self, stale_ns: float) -> bool:
        """
        Return True if the held samples follow a silence beyond ``stale_ns``: a pause.

        The silence is from the last release to the first held sample's receipt (held
        samples before an agreeing run came after the silence too).
        """
        return (bool(self.held) and self._last is not None
                and self.held[0].receipt - self._last[3] > stale_ns)

    def _resync_after_wait(self, releases: list) -> None:
        """
        Start the clock again at the newest held sample: they waited past the stale bound.

        They neither came back to the line nor agreed on a new phase; the newest is the
        best guess of the present, and the old period places the others before it.
        """
        held, self.held = self.held, []
        last = held[-1]
        self._resync(f'{len(held)} samples held for the stale bound, late and disagreeing',
                     last.seq, last.receipt, last.sent)
        line = self._placing_line()
        for h in held:
            t = self._place(line, h.seq, h.source, h.receipt)
            self._released(releases, Release(h.payload, t, 0), h.seq, h.source, h.receipt)

    def _release(self, payload: Any, seq: int, receipt: int, source: Optional[int],
                 releases: list, real_gap: bool = False) -> Timing:
        """
        Time the sample, with the relabel that keeps the spacing it should have.

        The relabel is how far the previous sample's time moved: under the placing line
        (:meth:`_placing_line`), or under the stamps' map (source).  After a real gap there
        is none.  No time is later than its sample's bound (:meth:`_bound`): a held sample
        received under a line that rose since (a late pair received together) is timed
        there.
        """
        last = self._last
        by_stamp = self.state == 'source' and source is not None
        line = None if by_stamp else self._placing_line()
        if by_stamp:
            t = min(self.stamps.time(source), receipt)
        else:
            t = self._place(line, seq, source, receipt)
        shift = 0
        if last is not None and not real_gap:
            k0, t0, s0, r0 = last
            if not by_stamp and line is not None:
                shift = self._place(line, k0, s0, r0) - t0
            elif by_stamp and s0 is not None:
                shift = min(self.stamps.time(s0), r0) - t0
        self._released(releases, Release(payload, t, shift), seq, source, receipt)
        return Timing('timed', releases)

    def _released(self, releases: list, rel: Release, seq: int, source: Optional[int],
                  receipt: int) -> None:
        """Hand out ``rel`` (sample ``seq``) and keep it as the last release."""
        releases.append(rel)
        self._last = (seq, rel.t_ns, source, receipt)
        self._recent.append((seq, rel.payload))

    def lead(self) -> int:
        """
        Return the least transport delay, ns: what the receipts add to every sample's time.

        The least receipt less source stamp seen, while the stamps are the node's clock
        (:class:`StampMap`) and it is within ``TRANSPORT_NS``; else 0.  It is the least ever
        seen, so a writer's clock that falls behind leaves it alone (only the receipts'
        line, which follows the node's clock, moves), and one that runs ahead lowers it
        smoothly to zero, where the map finds it ahead.
        """
        least = self._link_delay()
        return least if least is not None else 0

    def _link_delay(self) -> Optional[int]:
        """Return the least receipt less source stamp if it is a transport's, else None."""
        least = self.stamps.least
        if (not self._by_source or not self.stamps.synced or least is None
                or not 0 <= least <= TRANSPORT_NS):
            return None
        return least

    def placed_by(self) -> str:
        """Return what places the samples now: 'source stamps' or 'receipts'."""
        return 'source stamps' if self.state == 'source' else self._placed

    def _writer_places(self) -> bool:
        """
        Return True if the writer's line places the samples (``SAME_CLOCK_NS``).

        Once the stamps' map tilts beyond it, the writer's clock is another one for good (a
        clock that drifts goes on drifting): the receipts place until a new owner.  The
        tilt is judged every ``TILT_EVERY_NS`` of the stamps, not at every placement.  A map
        whose slope is off 1 by more than ``RATE_SPREAD`` is no clock's rate but receipts
        bunched (the first samples delivered at once after discovery): it is judged again
        at the next sample, and tells of no drift.
        """
        if self._drifts or self._link_delay() is None:
            return False
        sent = self.sent.line
        if sent is None or sent.num <= 0:
            return False
        h = self.stamps.hull  # never restarted: a late run or a re-synchronisation leaves it
        newest = h.last[0]
        if self._tilt_judged is not None and newest - self._tilt_judged < TILT_EVERY_NS:
            return True
        tilt = h.line()
        if tilt is not None and _off_rate(tilt):
            return True  # bunched receipts: no rate, so no drift (the writer's line places)
        self._tilt_judged = newest
        if (tilt is not None and abs(tilt.slope - 1.0) * h.span - h.bend(tilt) > SAME_CLOCK_NS
                and _tilts_throughout(h, tilt)):
            self._drifts = True
            self._log(WARN, f'{self._name}: the source stamps drift from the receipts '
                            f'({(tilt.slope - 1.0) * 1e6:+.0f} ppm): another clock; the '
                            'receipts place the samples')
            return False
        return True

    def _place(self, line: Optional[Callable[[int], int]], seq: int, source: Optional[int],
               receipt: int) -> int:
        """Return sample ``seq``'s time: on ``line``, never after its bound."""
        bound = self._bound(source, receipt)
        return min(line(seq), bound) if line is not None else bound

    def _bound(self, source: Optional[int], receipt: int) -> int:
        """
        Return the latest time a sample can have been taken: its stamp, or its receipt.

        Its source stamp where that is the node's clock (the map says so, no drift was seen,
        and it lies within ``TRANSPORT_NS`` before the receipt); else its receipt less the
        least transport delay.
        """
        if (source is not None and self._by_source and self.stamps.synced
                and not self._drifts and 0 <= receipt - source <= TRANSPORT_NS):
            return source
        return receipt - self.lead()

    def _placing_line(self) -> Optional[Callable[[int], int]]:
        """
        Return the line that places sample k on the node's clock.

        The writer's line while its stamps are the node's clock (:meth:`_writer_places`),
        and while the receipts are bunched under a straight line of stamps
        (:meth:`_disagree`), mapped onto the node's clock by the stamps' map; else the
        receipts' line, less the least transport delay (:meth:`lead`).
        """
        writer = self._writer_places()
        self._placed = 'source stamps' if writer else 'receipts'
        if writer or (self._releasing_young and self._disagree(young=True)) or self._disagree():
            sent, stamps = self.sent.line, self.stamps
            if stamps.synced:  # the stamps are the node's clock: the writer's line as it is
                return sent.value
            return lambda k: stamps.time(sent.value(k))
        line, lead = self.recv.line, self.lead()
        if line is None:
            return None
        return line.value if not lead else (lambda k: line.value(k) - lead)

    # -- transitions ---------------------------------------------------------------------------
    def _first(self, seq: int, receipt: int, source: Optional[int]) -> None:
        self._first_receipt = receipt
        self.recv.add(seq, receipt)
        if self._by_source:
            self.sent.add(seq, source)
        self._add_long(seq, receipt, source)
        self._enter('first', 'the first sample, timed by its own stamp')

    def _lock(self, reason: str) -> None:
        if self.state != 'locked':
            self._enter('locked', reason)

    def _to_source(self, reason: str) -> None:
        self._enter('source', f'{reason}: the stamps fit no clock; timed by the source '
                              'stamps', WARN)

    def _resync(self, reason: str, seq: int, receipt: int, sent: int,
                pause: bool = False) -> None:
        """
        Start the clock's hulls again at sample ``seq`` (the period stays as the prior).

        The long hulls go on with every sample, so a second start within REGULAR_SAMPLES
        over bent long hulls is a wandering phase (SOURCE).  After a ``pause`` (a silence
        beyond the stale bound) the old phase is over for certain: the long hulls start
        again with the new one, and this start is nobody's second (a rig's first samples
        after a pause are often late, and the clock re-synchronises again onto the earlier
        ones: no wandering).
        """
        self.resyncs += 1
        again = (not pause and self._started is not None
                 and seq - self._started < REGULAR_SAMPLES)
        self._started = seq
        if self._long is None:  # the long hulls go on with the points so far
            self._long = (self.recv.hull, self.sent.hull)
        self.recv.restart(seq, receipt)
        if self._by_source:
            self.sent.restart(seq, sent)
        if pause:
            self._long = None  # the clocks' new hulls are the long ones until the next start
            self._after_pause = True
        self._add_long(seq, receipt, sent)
        self.bend_ns = 0
        self._near = [0, 0]
        if self.state == 'source':
            return
        if again and self._by_source and self._wanders():
            self._to_source(f're-synchronised again within {REGULAR_SAMPLES} samples ({reason})')
            return
        prior = self.recv.prior or self.fixed
        self._enter('locked' if prior else 'first', 're-synchronised: ' + reason, WARN)

    def _rephase(self, reason: str, seq: int, receipt: int, sent: int) -> None:
        """
        Start the lines again at a sample earlier than the writer's (a re-synchronisation).

        Delays only add, so a sample earlier than the line by more than the lateness bound
        shows the line too high: a new phase taken for a run that was only late (a loaded
        publisher catching up), a young hull's tilt, a faster rate, a clock stepped back.
        The times before it are relabelled to the new line (no jump in the spacing).
        """
        if (self.state == 'locked' and self._started is not None and seq - self._started <= 1
                and not self._above_long_line(seq, sent)):
            # early again at the next sample, and earlier than the long line: the period is
            # wrong, not only the phase (a run above the long line is catching up: a line
            # through its bunched samples would take their spacing for the period)
            self.recv.prior = self.sent.prior = None
        self._resync(reason, seq, receipt, sent)

    def _judge_bend(self) -> None:
        """
        In SOURCE: back to the clock once the writer's hull fits one.

        That is: it spans ``RETURN_SAMPLES``, its envelope is straight (``BEND_SHARE``),
        and at least half of the samples since it started came within that of the line (a
        wandering phase can leave a straight envelope of a few points far below the rest).
        """
        writer = self._writer()
        if self.state != 'source' or writer.hull.span < RETURN_SAMPLES:
            return
        line, period = writer.line, writer.period
        if line is None or not period:
            return
        self.bend_ns = writer.hull.bend(line)
        seen, near = self._near
        if self.bend_ns <= BEND_SHARE * period and 2 * near >= seen and not self._disagree():
            self._started = None
            self._lock(f'the envelope is straight again ({self.bend_ns * 1e-3:.0f} us over '
                       f'{writer.hull.span} samples)')

    def restart(self, seq: int, receipt: int, reason: str) -> None:
        """Start again at a new owner: its first sample is the next one taken."""
        self.recv = _Clock(self.fixed)
        self.sent = _Clock(self.fixed)
        self.stamps = StampMap()
        self._drifts, self._tilt_judged, self._placed = False, None, 'receipts'
        self.held = []
        self._last = self._seen = self._started = None
        self._recent.clear()
        self.bend_ns = 0
        self._long, self._after_pause = None, False
        self._enter('waiting', reason, WARN)

    def offset_ns(self) -> float:
        """Return the node's time minus the source stamp at the newest stamp, ns."""
        h = self.stamps.hull
        if not h.points:
            return 0.0
        x = h.last[0]
        return float(self.stamps.time(x) - x)


def _values(payload: Any) -> Optional[tuple]:
    """Return a payload's displacements as a tuple (one, or one per joint), else None."""
    if isinstance(payload, float):
        return (payload,)
    if isinstance(payload, (tuple, list)) and all(isinstance(x, float) for x in payload):
        return tuple(payload)
    return None


def _smoother(times: list, others: list, payloads: list) -> bool:
    """
    Return True if the displacements of ``payloads`` vary less at ``times`` than at ``others``.

    The velocity's total variation under each timing (:func:`_speed_variation`); payloads
    that are no displacements tell nothing (False).
    """
    values = [_values(p) for p in payloads]
    if any(v is None for v in values):
        return False
    return _speed_variation(times, values) < _speed_variation(others, values)


def _speed_variation(times: list, values: list) -> float:
    """Return the total variation of the velocity of ``values`` at ``times`` (m/ns, summed)."""
    total, before = 0.0, None
    for i in range(1, len(times)):
        dt = max(times[i] - times[i - 1], 1)  # stamps alike: one ns apart
        speed = [(b - a) / dt for a, b in zip(values[i - 1], values[i])]
        if before is not None:
            total += sum(abs(x - y) for x, y in zip(speed, before))
        before = speed
    return total


def _tilts_throughout(h: LowerHull, tilt: Line) -> bool:
    """
    Return True if the map's envelope climbs with ``tilt`` over both quarters of its middle.

    A drifting clock moves the least delay at its rate over the whole span, so the envelope
    climbs (or falls) by a quarter of the tilt over each quarter of it, within a quarter of
    ``SAME_CLOCK_NS`` each.  Receipts delayed for a stretch by a loaded reader (a least delay
    of 50 us for 20 ms, then of 450 us for the next 20) climb in one step at the end: the
    newest point is a vertex by its place, and the edge to it tilts the line by 21000 ppm
    after 38 samples, where the envelope before it is flat.  Such a map is judged again.
    """
    first, middle, last = h.quarters()
    sign = 1 if tilt.slope > 1.0 else -1
    rises = [sign * (h.envelope(b) - h.envelope(a) - (b - a))
             for a, b in ((first, middle), (middle, last))]
    return min(rises) > SAME_CLOCK_NS / 4


def _off_rate(line: Line) -> bool:
    """Return True if the slope of a map of stamps onto receipts is no clock's rate."""
    return abs(line.slope - 1.0) > RATE_SPREAD


def _catches_up(lates: list, period: float) -> bool:
    """Return True if the lateness falls at each sample, by CATCH_UP_SHARE over the run."""
    return (all(b < a for a, b in zip(lates, lates[1:]))
            and lates[0] - lates[-1] > CATCH_UP_SHARE * period)


def _ratio(x: float) -> tuple[int, int]:
    """Return ``x`` as a ratio of integers (exact for the float it is)."""
    num, den = float(x).as_integer_ratio()
    return num, den


# -- the policy ------------------------------------------------------------------------------

class SampleTimes:
    """
    A sample's time on the node's clock: the policy of ``input_stamp``.

    * ``clock``: :class:`ClockTiming` on the publication sequence numbers and receipts
      (its SOURCE state on the source stamps); without sequence numbers, the receipt.
    * ``source``: :class:`StampTiming` on the DDS source stamps.
    * ``header``: :class:`StampTiming` on ``header.stamp``.
    * ``receipt``: the receipt.

    In every mode with sequence numbers, :class:`WriterStreams` gives the input to its
    first writer; another writer's samples are refused and counted (``foreign``).
    ``log(level, message)`` receives the state changes and the first sample of each
    foreign writer.  ``wait_first``: a first source or header stamp far behind its receipt
    waits for the second sample (:meth:`StampTiming._second`; the node's input mode).
    """

    def __init__(self, mode: str, rate_hz: float = 0.0, log: Optional[LogFn] = None,
                 wait_first: bool = True) -> None:
        if mode not in STAMP_MODES:
            raise ValueError(f"input_stamp {mode!r}: expected one of {', '.join(STAMP_MODES)}")
        self.mode = mode
        self._log = log or _quiet
        self.writers = WriterStreams()
        self.clock = ClockTiming(rate_hz, self._log) if mode == 'clock' else None
        self.stamp = (StampTiming(mode, self._log, wait_first) if mode in ('source', 'header')
                      else None)
        self._foreign_logged: set = set()
        self.foreign_writer: Optional[int] = None  # the latest foreign writer's number

    @property
    def period_ns(self) -> Optional[float]:
        """Return the publisher's period, ns, if the clock knows it."""
        return self.clock.period if self.clock is not None else None

    def stale_ns(self, timeout_ns: float) -> float:
        """Return the stale bound in use: input_timeout, or STALE_PERIODS of the clock."""
        clock = self.clock
        p = clock.recv.period if clock is not None else None  # period_ns, read in place
        return max(timeout_ns, STALE_PERIODS * p) if p else timeout_ns

    def owner(self, seq: Optional[int], stamp: int, receipt: int, timeout_ns: float) -> int:
        """
        Return the samples the owner lost before this one, or -1 if another writer sent it.

        A new owner (after the old one's silence) re-synchronises the clock.
        """
        if seq is None:
            return 0
        lost = self.writers.owner_continues(seq, stamp, receipt)
        if lost is not None:
            return lost
        handovers = self.writers.handovers
        w, lost = self.writers.take(seq, stamp, receipt, self.stale_ns(timeout_ns))
        if w is not self.writers.owner:
            self.foreign_writer = w.number
            if w.number not in self._foreign_logged and len(self._foreign_logged) < MAX_WRITERS:
                self._foreign_logged.add(w.number)
                self._log(2, f"input: {self.writers.describe(w.number)} is not the input's "
                             f'owner (writer #{self.writers.owner.number}): its samples are '
                             'refused and counted (samples_foreign)')
            return -1
        if self.writers.handovers != handovers:
            why = (f'writer #{w.number} owns the input after the silence of the previous owner')
            if self.clock is not None:
                self.clock.restart(seq, receipt, why)
            if self.stamp is not None:
                self.stamp.restart(why)
        return lost

    def take(self, receipt: int, source: Optional[int], seq: Optional[int],
             header: Optional[int], stale_ns: float, payload: Any) -> Timing:
        """Time one sample of the owner."""
        mode = self.mode
        if mode == 'receipt' or (mode == 'clock' and seq is None) or (
                mode == 'source' and source is None):
            return Timing('timed', [Release(payload, receipt, 0)])
        if mode == 'clock':
            return self.clock.take(seq, receipt, source, payload, stale_ns)
        stamp = header if mode == 'header' else source
        return self.stamp.take(stamp, receipt, stale_ns, payload)

    @property
    def alone(self) -> bool:
        """Return True while the clock has only its first sample and no line (clock mode)."""
        c = self.clock
        return c is not None and c.state == 'first' and c.recv.hull.points < 2

    @property
    def young(self) -> bool:
        """Return True while the clock holds its first samples for its line (clock mode)."""
        return self.clock is not None and self.clock.state == 'first'

    @property
    def resyncs(self) -> int:
        """Return the re-synchronisations so far (new owners included)."""
        policy = self.clock or self.stamp
        return (policy.resyncs if policy is not None else 0) + self.writers.handovers

    def poll(self, now: int, stale_ns: float = math.inf) -> list:
        """Return the held samples decided by now (clock mode; a stamp mode's first)."""
        if self.clock is not None:
            return self.clock.poll(now, stale_ns)
        return self.stamp.poll(now) if self.stamp is not None else []

    def state(self) -> StampState:
        """Return the state for diagnostics."""
        if self.clock is not None:
            c = self.clock
            p = c.period
            return StampState(self.mode, c.state, 1e9 / p if p else 0.0, float(c.bend_ns),
                              self.resyncs, c.offset_ns(),
                              len(c.held), c.last_transition, c.placed_by(),
                              float(c.lead()))
        if self.stamp is not None:
            s = self.stamp
            return StampState(self.mode, s.state, 0.0, 0.0, self.resyncs,
                              s.offset_ns(), 0, s.last_transition)
        return StampState(self.mode, 'receipt', 0.0, 0.0, self.writers.handovers, 0.0, 0,
                          'receipt (start)')
