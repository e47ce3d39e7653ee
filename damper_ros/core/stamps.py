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
Sample times from stamps: a publisher's sample clock, and a remote clock mapped onto ours.

A std_msgs/Float64 says nothing of when its value was sampled, but DDS gives each message its
writer's source timestamp and publication sequence number.  Publish and delivery delays only
ever add to the instant a sample was taken, so the sample instants of a fixed-rate publisher
lie on the *lower envelope* of its stamps:

* :class:`LowerEnvelope` fits ``y = a + b x`` under a stream of points that lie on or above
  it (plus jitter): a least-squares line through the minima of blocks of points, lowered to
  the lowest point of the window.
* :class:`SampleClock` recovers sample k's instant ``t(k) = a + b k`` from (sequence number,
  source stamp) pairs, with a bounded slew so that consecutive sample times stay regular.  A
  restarted sequence, a pause or a change of rate (stamps that stay off the clock)
  re-synchronises it; a stall's backlog (late, but published at once) does not.  A publisher
  whose stamps fit no clock (an envelope beyond a bound of a line) is not locked, and the
  caller falls back to the source stamps.
* :class:`SequenceTracker` counts lost samples from gaps in the sequence numbers.
* :class:`SampleTimes` is the policy of ``input_stamp`` built from these.
* :class:`OffsetEstimator` maps a source clock (another host's, unsynchronised and drifting)
  onto the receiver's: the lower envelope of ``receipt - source`` against ``receipt``, so that
  no sample time lies in the receiver's future.

Times are integer nanoseconds; the fits work relative to their first point, so wall-clock
sized times lose no precision.  No rclpy.
"""

from __future__ import annotations

from collections import deque
import math
from typing import NamedTuple, Optional

import numpy as np

__all__ = [
    'ClockState',
    'LowerEnvelope',
    'OffsetEstimator',
    'SampleClock',
    'SampleTimes',
    'SequenceTracker',
    'STAMP_MODES',
    'StampState',
]


def _percentile90(v: np.ndarray) -> float:
    """Return the 90th percentile of ``v`` (the element at rank 0.9 (n - 1), no interpolation)."""
    k = int(0.9 * (len(v) - 1))
    return float(np.partition(v, k)[k])


class LowerEnvelope:
    """
    The line ``y = a + b x`` under a window of points that only lie on or above it.

    ``window`` points are kept; every ``block`` points (every four blocks once the window
    holds four) the line is refitted: least squares through the lowest point of each block
    (with the residuals of the previous slope; on a full window, of the lower half of the
    blocks), then lowered to the lowest point of the window.  ``slope`` fixes ``b``.
    ``spread`` is the 90th percentile of the points' heights above the line (the jitter),
    ``fit_error`` that of the blocks' lowest points (how well the envelope is a line).  The
    first fit comes at ``MIN_POINTS``, with blocks of a quarter of the points (at most
    ``block``), so a line is there early and sharpens as the window fills.
    """

    MIN_POINTS = 48

    def __init__(self, window: int, block: int, slope: Optional[float] = None) -> None:
        self.window, self.block, self.fixed = window, block, slope
        self.reset()

    def reset(self) -> None:
        """Forget every point and the line."""
        self._x: deque = deque(maxlen=self.window)
        self._y: deque = deque(maxlen=self.window)
        self._origin: Optional[tuple[int, int]] = None
        self._since_fit = 0
        self.fits = getattr(self, 'fits', 0) + 1  # (a reset changes the line too)
        self.a = self.b = self.spread = self.fit_error = None

    def __len__(self) -> int:
        return len(self._x)

    @property
    def ready(self) -> bool:
        """Return True once a line has been fitted."""
        return self.b is not None

    def add(self, x: int, y: int) -> None:
        """Add a point (the line drops to it if it lies below); refit when a block is complete."""
        if self._origin is None:
            self._origin = (x, y)
        x0, y0 = self._origin
        self._x.append(x - x0)
        self._y.append(y - y0)
        if self.b is not None and (y - y0) - self.b * (x - x0) < self.a:
            self.a = (y - y0) - self.b * (x - x0)  # the envelope stays under every point
        self._since_fit += 1
        count = len(self._x)
        if count < self.MIN_POINTS:
            return
        block = min(self.block, count // 4)
        if self._since_fit >= (block if count < 4 * self.block else 4 * self.block):
            self._fit(block)

    def _fit(self, block: int) -> None:
        self._since_fit = 0
        self.fits += 1
        X = np.fromiter(self._x, dtype=float, count=len(self._x))
        Y = np.fromiter(self._y, dtype=float, count=len(self._y))
        if self.fixed is not None:
            b = self.fixed
        elif self.b is not None:
            b = self.b
        else:
            b = float(np.median(np.diff(Y) / np.maximum(np.diff(X), 1e-300)))
        n = len(X) // block * block
        Xb = X[len(X) - n:].reshape(-1, block)
        Yb = Y[len(Y) - n:].reshape(-1, block)
        for _ in range(2 if self.fixed is None else 1):  # the block minima move with the slope
            idx = np.argmin(Yb - b * Xb, axis=1)
            xm = Xb[np.arange(len(idx)), idx]
            ym = Yb[np.arange(len(idx)), idx]
            if self.fixed is None:  # least squares, the slope
                if len(X) >= 4 * self.block:  # on a full window, through the lower half
                    h = ym - b * xm  # of the blocks: blocks a loaded publisher sent late
                    low_half = h <= np.median(h)  # all through do not tilt it
                    xm, ym = xm[low_half], ym[low_half]
                dx = xm - xm.mean()
                b = float(dx @ (ym - ym.mean()) / max(float(dx @ dx), 1e-300))
        idx = np.argmin(Yb - b * Xb, axis=1)  # every block's lowest point, for the fit error
        xm, ym = Xb[np.arange(len(idx)), idx], Yb[np.arange(len(idx)), idx]
        r = Y - b * X
        low = float(r.min())
        self.a, self.b = low, b
        self.spread = _percentile90(r) - low
        # how well the envelope is a line: the blocks' lowest points above it
        self.fit_error = _percentile90(ym - b * xm) - low

    def value(self, x: int) -> float:
        """Return the line's y at ``x`` (absolute units)."""
        x0, y0 = self._origin
        return y0 + self.a + self.b * (x - x0)


class ClockState(NamedTuple):
    """What :class:`SampleClock` reports for diagnostics."""

    locked: bool
    rate_hz: float  # the estimated (or fixed) sample rate; 0 before the first fit
    residual_ns: float  # the envelope's distance from the clock (90th percentile of blocks)
    jitter_ns: float  # the stamps' spread above the clock (90th percentile)
    resyncs: int


class SampleClock:
    """
    Sample k's instant from (sequence number k, source stamp s) pairs of a fixed-rate writer.

    :meth:`update` returns the sample time: the fitted clock once there is a fit, else the
    stamp; :attr:`locked` says whether the fit is good enough to be used.
    ``rate_hz`` fixes the rate (0: estimate it).  Locked means an envelope within
    ``max_residual`` periods of a line: a regular publisher's on-time stamps lie on its
    clock whatever its publish jitter and stalls, an irregular one's wander off by many.
    The output moves at most ``slew`` (relative) per sample from the previous sample time
    plus one period, so consecutive sample times stay regular.
    """

    #: Stamps off the clock (later than 4 ``max_residual``, or earlier than one) for this many
    #: periods of stamp time, their lateness not falling, are a pause or a change of rate:
    #: re-synchronise.  The backlog of a stalled publisher is late too, but each of its samples
    #: less so than the one before (it is being caught up), and it returns to the line.
    MISFIT_PERIODS = 20

    def __init__(self, rate_hz: float = 0.0, window: int = 2000, block: int = 50,
                 max_residual: float = 1.0, slew: float = 5e-4) -> None:
        self.period = 1e9 / rate_hz if rate_hz > 0 else None
        self.max_residual_periods, self.slew = max_residual, slew
        self.env = LowerEnvelope(window, block, slope=self.period)
        self.resyncs = 0
        self._restart()

    def _restart(self) -> None:
        self.env.reset()
        self._prev: Optional[tuple[int, int]] = None  # (k, stamp) of the previous sample
        self._out: Optional[tuple[int, float]] = None  # (k, time) of the previous locked output
        # (stamp, lateness) that began the current run off the clock
        self._misfit_since: Optional[tuple[int, float]] = None
        self._judgement: tuple = (-1, False, math.inf)  # (fits, locked, bound) of the last fit

    @property
    def locked(self) -> bool:
        """Return True if the stamps fit a clock (the output is the fitted clock)."""
        return self._judged()[0]

    @property
    def max_residual(self) -> float:
        """
        Return the bound on the envelope's distance from the clock, ns.

        ``max_residual`` periods once the window holds four blocks; less on fewer points (by
        the square root of their share), as a random walk is nearer a line the shorter it is.
        """
        return self._judged()[1]

    def _judged(self) -> tuple[bool, float]:
        """Return (locked, bound), judged once per fit (they change only when the line does)."""
        env = self.env
        if self._judgement[0] != env.fits:
            b = env.b if env.ready else self.period
            if not b:
                bound = math.inf
            else:
                young = min(1.0, len(env) / (4 * env.block))
                bound = self.max_residual_periods * b * math.sqrt(young)
            self._judgement = (env.fits, env.ready and env.fit_error <= bound, bound)
        return self._judgement[1], self._judgement[2]

    def state(self) -> ClockState:
        """Return the state for diagnostics."""
        b = self.env.b if self.env.ready else self.period
        ready = self.env.ready
        return ClockState(self.locked, 1e9 / b if b else 0.0,
                          self.env.fit_error if ready else 0.0,
                          self.env.spread if ready else 0.0, self.resyncs)

    def update(self, k: int, stamp_ns: int) -> int:
        """Take sample ``k``'s source stamp; return the sample's time, ns."""
        prev = self._prev
        if prev is not None and k <= prev[0]:
            self.resyncs += 1  # a restarted sequence
            self._restart()
        self._prev = (k, stamp_ns)
        line = self.env.value(k) if self.env.ready else None  # before this point lowers it
        self.env.add(k, stamp_ns)
        if not self.env.ready:
            self._out = None
            return stamp_ns
        if line is None:
            line = self.env.value(k)
        late, bound = stamp_ns - line, self.max_residual
        if self.locked and (late > 4 * bound or late < -bound):
            run = self._misfit_since
            if run is None or 0 < late < run[1] - self.env.b:
                self._misfit_since = (stamp_ns, late)  # a new run, or a backlog caught up
            elif stamp_ns - run[0] >= self.MISFIT_PERIODS * self.env.b:
                self.resyncs += 1  # a pause or a change of rate: the lateness stays or grows
                self._restart()
                return self.update(k, stamp_ns)  # the first point of a new fit: the stamp
        else:
            self._misfit_since = None
        target = min(self.env.value(k), float(stamp_ns))  # never after it was published
        out = self._out
        if out is None:
            t = target
        else:
            step = self.env.b * (k - out[0])
            t = out[1] + step
            # a young fit moves more: up to ten times the slew until the window has 4 blocks
            young = 4 * self.env.block / max(len(self.env), 1)
            bound = self.slew * min(max(young, 1.0), 10.0) * abs(step)
            t += min(max(target - t, -bound), bound)
        self._out = (k, t)
        return int(round(t))


class OffsetEstimator:
    """
    A source clock mapped onto the receiver's: ``local = source + offset(receipt)``.

    The offset is the lower envelope of ``receipt - source`` (transport delay plus the clocks'
    offset; delays only add) against the receipt time, so it follows a drifting source clock;
    before the first fit the running minimum serves.  The offset in use follows that
    estimate at most ``SLEW`` (relative, per source time) so that a newly seen shorter
    delay does not shorten an interval between two samples; a mapped time is never after
    its receipt.  :attr:`ready` after ``LowerEnvelope.MIN_POINTS`` messages.
    """

    SLEW = 1e-3

    def __init__(self, window: int = 2000, block: int = 50) -> None:
        self.env = LowerEnvelope(window, block)
        self._min: Optional[int] = None
        self._last_source: Optional[int] = None
        self.offset_ns: Optional[float] = None  # the offset in use, ns

    @property
    def ready(self) -> bool:
        """Return True once the estimate rests on enough messages."""
        return len(self.env) >= LowerEnvelope.MIN_POINTS

    def observe(self, source_ns: int, receipt_ns: int) -> None:
        """Add a message stamped ``source_ns`` and received at ``receipt_ns``."""
        d = receipt_ns - source_ns
        self._min = d if self._min is None else min(self._min, d)
        self.env.add(receipt_ns, d)
        estimate = self.env.value(receipt_ns) if self.env.ready else float(self._min)
        if self.offset_ns is None or not self.ready:
            self.offset_ns = estimate
        else:
            bound = self.SLEW * max(0, source_ns - self._last_source)
            self.offset_ns += min(max(estimate - self.offset_ns, -bound), bound)
        self._last_source = source_ns

    def to_local(self, source_ns: float, limit_ns: int) -> int:
        """Return the receiver-clock time of ``source_ns`` (after ``observe``), not after limit."""
        # an integer stamp stays exact (a float holds 1.8e18 ns only to 256 ns)
        local = (source_ns + int(round(self.offset_ns)) if isinstance(source_ns, int)
                 else int(round(source_ns + self.offset_ns)))
        return min(local, limit_ns)

    def local(self, source_ns: int, receipt_ns: int) -> int:
        """Return the receiver-clock time of a sample stamped ``source_ns``, received then."""
        self.observe(source_ns, receipt_ns)
        return self.to_local(source_ns, receipt_ns)


class SequenceTracker:
    """
    Lost samples: gaps in the publication sequence numbers, per publisher.

    DDS numbers each writer's messages 1, 2, 3, ...; the message info does not name the
    writer, so publishers are told apart by their sequences: a number continues the
    sequence whose last number is the highest below it.  A number at or below every
    sequence's last, or beyond ``MAX_GAP`` of it, starts a new sequence (a new or
    restarted publisher); at most ``MAX_STREAMS`` are kept, the least recent is forgotten.
    """

    MAX_STREAMS = 8
    MAX_GAP = 1 << 20

    def __init__(self) -> None:
        self.last: list[int] = []  # the last number of each sequence, most recent last
        self.lost = 0

    def add(self, k: int) -> int:
        """Take sequence number ``k``; return the samples lost just before it (0 or more)."""
        below = [i for i, last in enumerate(self.last) if last < k <= last + self.MAX_GAP]
        if not below:
            self.last.append(k)
            if len(self.last) > self.MAX_STREAMS:
                del self.last[0]
            return 0
        i = max(below, key=lambda j: self.last[j])
        gap = k - self.last[i] - 1
        del self.last[i]
        self.last.append(k)
        self.lost += gap
        return gap


#: The clock takes over from the source stamps after a sample stamped within this share of a
#: period of the clock.
SWITCH_TOLERANCE = 0.05
#: What times a sample: the modes of ``input_stamp`` after ``auto`` is resolved.
STAMP_MODES = ('clock', 'source', 'header', 'receipt')


class StampState(NamedTuple):
    """What :class:`SampleTimes` reports for diagnostics."""

    mode: str  # the configured mode
    in_use: str  # what timed the latest sample: clock, source, header, receipt (or locking)
    rate_hz: float  # the publisher's sample rate (clock: the fit; 0 when unknown)
    residual_ns: float  # the envelope's distance from the fitted clock (clock only)
    jitter_ns: float  # the stamps' spread above the fitted clock (clock only)
    resyncs: int  # re-synchronisations of the clock (pause, restart, change of rate)
    offset_ns: float  # receipt minus source, the least (transport delay + clock offset)


class SampleTimes:
    """
    A sample's time on the receiver's clock from its stamps: the policy of ``input_stamp``.

    * ``clock``: the publisher's sample clock (:class:`SampleClock`) on the source stamps
      and sequence numbers, mapped by the :class:`OffsetEstimator`.  Until the first fit
      (``LowerEnvelope.MIN_POINTS`` samples after a start or a re-synchronisation) a sample
      has no time (None: the caller holds it back, as a late stamp would put it up to the
      publisher's jitter off and its velocity with it, and times it with :meth:`retime`
      once a time comes).  The young fit is trusted until the window holds four blocks.
      Stamps that then fit no clock (an irregular publisher) are timed by their mapped
      source stamps, which is logged once; a clock once locked on a whole window is kept
      through a misfit (a loaded publisher), also logged, until a pause or a new rate
      re-synchronises it; the return to the clock waits for a fit well
      within the bound and a sample stamped on time, so that no interval between two
      samples is shortened by a late stamp.
    * ``source``: the source stamp, mapped by the offset estimator (no time for the first
      ``LowerEnvelope.MIN_POINTS`` samples, on which the offset's first estimate rests).
    * ``header``: the message's own stamp, as it is (a stamped publisher's clock is the
      receiver's, as ROS assumes for header stamps).
    * ``receipt``: the receipt time.

    ``log(level, message)`` receives the fallback and the return to the clock.
    """

    def __init__(self, mode: str, rate_hz: float = 0.0, log=None) -> None:
        if mode not in STAMP_MODES:
            raise ValueError(f"input_stamp {mode!r}: expected one of {', '.join(STAMP_MODES)}")
        self.mode = mode
        self.clock = SampleClock(rate_hz) if mode == 'clock' else None
        self.offset = OffsetEstimator() if mode in ('clock', 'source') else None
        self.sequences = SequenceTracker()
        self.in_use = mode if mode in ('header', 'receipt') else 'source'
        self._log = log or (lambda level, message: None)
        self._fell_back = False
        self._prev: Optional[tuple[int, int]] = None  # (seq, source stamp) of the last sample
        # the clock's re-synchronisation count when it was last locked on a full window of
        # 2000 samples (a clock proven so is kept through a misfit; None: not proven)
        self._proven: Optional[int] = None
        self._held = False

    def time_of(self, receipt_ns: int, source_ns: Optional[int] = None,
                seq: Optional[int] = None, header_ns: Optional[int] = None,
                now_ns: Optional[int] = None) -> Optional[int]:
        """
        Return the sample's time, ns (None: not yet); unused stamps may be None.

        ``now_ns``, the receiver's time now (default: the receipt), bounds a mapped time: the
        DDS receipt stamp is read on its own and may lie a few microseconds off the source's.
        """
        limit = receipt_ns if now_ns is None else now_ns
        mode = self.mode
        if mode == 'receipt' or (mode != 'header' and source_ns is None):
            return receipt_ns
        if mode == 'header':
            return header_ns
        self.offset.observe(source_ns, receipt_ns)
        if mode == 'source' or seq is None:
            if not self.offset.ready:
                self.in_use = 'locking'
                return None  # the offset rests on a handful of delays yet
            self.in_use = 'source'
            return self.offset.to_local(source_ns, limit)
        c = self.clock
        t = c.update(seq, source_ns)
        prev, self._prev = self._prev, (seq, source_ns)
        if not (c.env.ready and self.offset.ready):
            self.in_use = 'locking'
            return None  # no fit yet: the sample waits for one
        locked = c.locked
        if not locked and self.in_use in ('locking', 'clock') and len(c.env) < 4 * c.env.block:
            # a young fit that misses its bound is not yet evidence against the clock (a
            # loaded publisher's first stamps are late and scattered); a late source stamp
            # would be the worse time.  The window decides once it holds four blocks.
            locked = True
        full = len(c.env) >= c.env.window  # a whole window locked: an irregular publisher
        if self._proven is not None and self._proven != c.resyncs:  # wanders off
            self._proven = None  # a new fit after a pause or a change of rate: prove it again
        if locked and full and self.in_use == 'clock':
            self._proven = c.resyncs
            self._held = False
        elif not locked and self._proven is not None and self.in_use == 'clock':
            # a publisher whose clock held over a whole window and now misses its bound is a
            # loaded one (whole blocks of its stamps late), not an irregular one: the late
            # stamps would be the worse times (spikes), and a pause or a new rate
            # re-synchronises the clock instead.  Said once per episode.
            locked = True
            if not self._held:
                self._held = True
                self._log(1, f'input_stamp clock: the stamps are off the clock (residual '
                             f'{c.env.fit_error * 1e-3:.0f} us > {c.max_residual * 1e-3:.0f} us): '
                             'keeping the clock (a loaded publisher sends late)')
        if locked and self.in_use == 'source' and prev is not None:
            # back from the source stamps to the clock: on a fit well within the bound (no
            # flapping at its edge), after a stamp on time (no interval shortened)
            locked = (c.env.fit_error <= 0.5 * c.max_residual
                      and prev[1] - c.env.value(prev[0]) <= SWITCH_TOLERANCE * c.env.b)
            t = t if locked else source_ns
        if locked:
            if self._fell_back:
                self._fell_back = False
                self._log(0, 'input_stamp clock: the stamps fit a clock again; '
                             'sample times from the clock')
            self.in_use = 'clock'
        else:
            self.in_use, t = 'source', source_ns
            if c.env.ready and not self._fell_back:
                self._fell_back = True
                self._log(1, f'input_stamp clock: the stamps fit no clock (residual '
                             f'{c.env.fit_error * 1e-3:.0f} us > {c.max_residual * 1e-3:.0f} us): '
                             'sample times from the source stamps')
        return self.offset.to_local(t, limit)

    def retime(self, limit_ns: int, source_ns: int, seq: Optional[int]) -> int:
        """Return the time of a sample that came before :meth:`time_of` could time it."""
        t = source_ns
        if self.mode == 'clock' and seq is not None and self.in_use == 'clock':
            t = min(self.clock.env.value(seq), float(source_ns))
        return self.offset.to_local(t, limit_ns)

    def state(self) -> StampState:
        """Return the state for diagnostics."""
        c = self.clock.state() if self.clock is not None else None
        return StampState(
            self.mode,
            self.in_use,
            c.rate_hz if c is not None else 0.0,
            c.residual_ns if c is not None else 0.0,
            c.jitter_ns if c is not None else 0.0,
            c.resyncs if c is not None else 0,
            self.offset.offset_ns if self.offset is not None and self.offset.offset_ns is not None
            else 0.0,
        )
