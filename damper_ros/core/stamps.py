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
  pause, a restarted sequence or a lasting misfit (a change of rate) re-synchronises it; a
  publisher whose stamps fit no clock (residuals beyond a bound) is not locked, and the
  caller falls back to the source stamps.
* :class:`OffsetEstimator` maps a source clock (another host's, unsynchronised and drifting)
  onto the receiver's: the lower envelope of ``receipt - source`` against ``receipt``, so that
  no sample time lies in the receiver's future.

Times are integer nanoseconds; the fits work relative to their first point, so wall-clock
sized times lose no precision.  No rclpy.
"""

from __future__ import annotations

from collections import deque
from typing import NamedTuple, Optional

import numpy as np

__all__ = ['ClockState', 'LowerEnvelope', 'OffsetEstimator', 'SampleClock']


class LowerEnvelope:
    """
    The line ``y = a + b x`` under a window of points that only lie on or above it.

    ``window`` points are kept; every ``block`` points the line is refitted: least squares
    through the lowest point of each block (with the residuals of the previous slope), then
    lowered to the lowest point of the window.  ``slope`` fixes ``b``.  ``spread`` is the
    90th percentile of the points' heights above the line.
    """

    def __init__(self, window: int, block: int, slope: Optional[float] = None) -> None:
        self.window, self.block, self.fixed = window, block, slope
        self.reset()

    def reset(self) -> None:
        """Forget every point and the line."""
        self._x: deque = deque(maxlen=self.window)
        self._y: deque = deque(maxlen=self.window)
        self._origin: Optional[tuple[int, int]] = None
        self._since_fit = 0
        self.a = self.b = self.spread = None

    def __len__(self) -> int:
        return len(self._x)

    @property
    def ready(self) -> bool:
        """Return True once a line has been fitted."""
        return self.b is not None

    def add(self, x: int, y: int) -> None:
        """Add a point; refit when a block is complete."""
        if self._origin is None:
            self._origin = (x, y)
        x0, y0 = self._origin
        self._x.append(x - x0)
        self._y.append(y - y0)
        self._since_fit += 1
        if self._since_fit >= self.block and len(self._x) >= 4 * self.block:
            self._fit()

    def _fit(self) -> None:
        self._since_fit = 0
        X = np.fromiter(self._x, dtype=float, count=len(self._x))
        Y = np.fromiter(self._y, dtype=float, count=len(self._y))
        if self.fixed is not None:
            b = self.fixed
        elif self.b is not None:
            b = self.b
        else:
            b = float(np.median(np.diff(Y) / np.maximum(np.diff(X), 1e-300)))
        n = len(X) // self.block * self.block
        Xb = X[len(X) - n:].reshape(-1, self.block)
        Yb = Y[len(Y) - n:].reshape(-1, self.block)
        for _ in range(2 if self.fixed is None else 1):  # the block minima move with the slope
            idx = np.argmin(Yb - b * Xb, axis=1)
            xm = Xb[np.arange(len(idx)), idx]
            ym = Yb[np.arange(len(idx)), idx]
            if self.fixed is None:
                b = float(np.polyfit(xm, ym, 1)[0])
        r = Y - b * X
        low = float(r.min())
        self.a, self.b = low, b
        self.spread = float(np.percentile(r - low, 90))

    def value(self, x: int) -> float:
        """Return the line's y at ``x`` (absolute units)."""
        x0, y0 = self._origin
        return y0 + self.a + self.b * (x - x0)


class ClockState(NamedTuple):
    """What :class:`SampleClock` reports for diagnostics."""

    locked: bool
    rate_hz: float  # the estimated (or fixed) sample rate; 0 before the first fit
    residual_ns: float  # the stamps' spread above the fitted clock (90th percentile)
    resyncs: int


class SampleClock:
    """
    Sample k's instant from (sequence number k, source stamp s) pairs of a fixed-rate writer.

    :meth:`update` returns the sample time: the fitted clock when locked, else the stamp.
    ``rate_hz`` fixes the rate (0: estimate it).  Locked means a fit whose spread is at most
    ``max_residual_ns``.  The output moves at most ``slew`` (relative) per sample from the
    previous sample time plus one period, so consecutive sample times stay regular.
    """

    #: A stamp this many periods after the previous one is a pause: re-synchronise.
    PAUSE_PERIODS = 20
    #: This many samples in a row off the clock by more than 4 ``max_residual_ns``: re-synchronise.
    MISFIT_RUN = 20

    def __init__(self, rate_hz: float = 0.0, window: int = 2000, block: int = 50,
                 max_residual_ns: float = 500_000.0, slew: float = 5e-4) -> None:
        self.period = 1e9 / rate_hz if rate_hz > 0 else None
        self.max_residual, self.slew = max_residual_ns, slew
        self.env = LowerEnvelope(window, block, slope=self.period)
        self.resyncs = 0
        self._restart()

    def _restart(self) -> None:
        self.env.reset()
        self._prev: Optional[tuple[int, int]] = None  # (k, stamp) of the previous sample
        self._out: Optional[tuple[int, float]] = None  # (k, time) of the previous locked output
        self._misfits = 0

    @property
    def locked(self) -> bool:
        """Return True if the stamps fit a clock (the output is the fitted clock)."""
        return self.env.ready and self.env.spread <= self.max_residual

    def state(self) -> ClockState:
        """Return the state for diagnostics."""
        b = self.env.b if self.env.ready else self.period
        return ClockState(self.locked, 1e9 / b if b else 0.0,
                          self.env.spread if self.env.ready else 0.0, self.resyncs)

    def update(self, k: int, stamp_ns: int) -> int:
        """Take sample ``k``'s source stamp; return the sample's time, ns."""
        prev = self._prev
        if prev is not None:
            spacing = self.env.b if self.env.ready else (self.period or 0.0)
            if k <= prev[0] or (spacing and stamp_ns - prev[1] > self.PAUSE_PERIODS * spacing
                                * (k - prev[0])):
                self.resyncs += 1  # a restarted sequence or a pause
                self._restart()
        self._prev = (k, stamp_ns)
        self.env.add(k, stamp_ns)
        if not self.locked:
            self._out = None
            return stamp_ns
        target = min(self.env.value(k), float(stamp_ns))  # never after it was published
        if target < stamp_ns - 4 * self.max_residual:
            self._misfits += 1
            if self._misfits >= self.MISFIT_RUN:  # the clock no longer fits: a change of rate
                self.resyncs += 1
                self._restart()
                return self.update(k, stamp_ns)  # the first point of a new fit: the stamp
        else:
            self._misfits = 0
        out = self._out
        if out is None:
            t = target
        else:
            step = self.env.b * (k - out[0])
            t = out[1] + step
            bound = self.slew * abs(step)
            t += min(max(target - t, -bound), bound)
        self._out = (k, t)
        return int(round(t))


class OffsetEstimator:
    """
    A source clock mapped onto the receiver's: ``local = source + offset(receipt)``.

    The offset is the lower envelope of ``receipt - source`` (transport delay plus the clocks'
    offset; delays only add) against the receipt time, so it follows a drifting source clock;
    a mapped time is never after its receipt.  Before the first fit the running minimum serves.
    """

    def __init__(self, window: int = 2000, block: int = 50) -> None:
        self.env = LowerEnvelope(window, block)
        self._min: Optional[int] = None
        self.offset_ns: Optional[float] = None  # the offset last used, ns

    def local(self, source_ns: int, receipt_ns: int) -> int:
        """Return the receiver-clock time of a sample stamped ``source_ns``, received then."""
        d = receipt_ns - source_ns
        self._min = d if self._min is None else min(self._min, d)
        self.env.add(receipt_ns, d)
        offset = self.env.value(receipt_ns) if self.env.ready else float(self._min)
        self.offset_ns = offset
        return min(int(round(source_ns + offset)), receipt_ns)
