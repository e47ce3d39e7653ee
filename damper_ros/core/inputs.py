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


"""The input line: ``u_m(t)`` through timed samples, shared by the node and the offline tools."""

from __future__ import annotations

import copy
from typing import Optional

from .backend import Backend, get_backend

__all__ = ['PiecewiseLinearInput']


class PiecewiseLinearInput:
    """
    ``u_m(t)`` through samples ``(t_k, u_k)`` (integer nanoseconds, metres).

    Segment ``k`` covers ``(t_{k-1}, t_k]``: :meth:`slope` at a sample time is
    the slope of the segment that ends there (the step that ends at ``t_k``
    uses the samples up to ``t_k``).  Before the first sample, the first value
    holds; beyond the last one, the last value holds and the slope is 0.
    Queries must not go backwards in time by more than ``keep`` samples; old
    samples are dropped, so memory stays bounded in a long-running node.
    """

    def __init__(self, keep: int = 4, backend: Optional[Backend] = None) -> None:
        self._t: list[int] = []
        self._u: list[float] = []
        self._keep = max(2, keep)
        self._half_end = (backend or get_backend()).half_end

    def __len__(self) -> int:
        return len(self._t)

    def push(self, t_ns: int, u: float) -> None:
        """Add a sample; ``t_ns`` must increase (an equal time replaces the last value)."""
        if self._t and t_ns <= self._t[-1]:
            if t_ns == self._t[-1]:
                self._u[-1] = u
                return
            raise ValueError(f'sample time {t_ns} ns is before the last one ({self._t[-1]} ns)')
        self._t.append(t_ns)
        self._u.append(u)
        if len(self._t) > self._keep:
            del self._t[0]
            del self._u[0]

    def copy(self) -> 'PiecewiseLinearInput':
        """Return an independent line with the same knots (and the same kernel)."""
        other = copy.copy(self)
        other._t, other._u = list(self._t), list(self._u)
        return other

    def trim(self, t_ns: int) -> None:
        """Forget the samples that no query at a time ``> t_ns`` needs (keeps at least two)."""
        ts, us = self._t, self._u
        k = 0
        while len(ts) - k > 2 and ts[k + 1] <= t_ns:
            k += 1
        if k:
            del ts[:k]
            del us[:k]

    def shift(self, shift_ns: int) -> None:
        """Relabel every sample time by ``shift_ns`` (the values stay)."""
        self._t = [t + shift_ns for t in self._t]

    @property
    def last(self) -> tuple[int, float]:
        return self._t[-1], self._u[-1]

    def covers(self, t0_ns: int, t1_ns: int, max_gap_ns: float) -> bool:
        """
        Return True if samples hold ``[t0_ns, t1_ns]``: no gap between them above ``max_gap_ns``.

        False if the line starts after ``t0_ns`` (its oldest samples were dropped) or ends
        before ``t1_ns``.
        """
        ts = self._t
        if not ts or ts[0] > t0_ns or ts[-1] < t1_ns:
            return False
        prev = ts[0]
        for t in ts[1:]:
            if t - prev > max_gap_ns:
                return False
            if t >= t1_ns:
                return True
            prev = t
        return True

    def _segment(self, t_ns: int) -> int:
        """Index k >= 1 of the segment (t_{k-1}, t_k] holding t_ns, or 0/len for outside."""
        ts = self._t
        k = len(ts) - 1
        while k > 0 and ts[k - 1] >= t_ns:
            k -= 1
        return k

    def value(self, t_ns: float) -> float:
        """``u_m`` at ``t_ns`` (m); linear between samples."""
        ts, us = self._t, self._u
        if t_ns >= ts[-1]:
            return us[-1]
        k = self._segment(t_ns)
        if k == 0:
            return us[0]
        t0, t1 = ts[k - 1], ts[k]
        return us[k - 1] + (us[k] - us[k - 1]) * ((t_ns - t0) / (t1 - t0))

    def half_end(self, t_ns: int, dt_ns: int, n: int) -> tuple[list[float], list[float]]:
        """
        ``u_m`` at ``t + (j + 1/2) dt`` and at ``t + (j + 1) dt`` for ``j < n``: two lists, m.

        The stepping's inputs in one pass.  Times are doubled and kept as integers, so
        every query time is exact however large ``t_ns`` is (wall-clock ns since 1970
        exceed the 2^53 that a float holds exactly), and the fraction within a segment
        is one correctly rounded division of two integers.  Compiled as
        ``damper_ros.core._kernel.half_end`` (the same numbers).
        """
        return self._half_end(self._t, self._u, t_ns, dt_ns, n)

    def slope(self, t_ns: float) -> float:
        """``d u_m / dt`` of the segment holding ``t_ns`` (m/s)."""
        ts, us = self._t, self._u
        if t_ns > ts[-1] or len(ts) < 2:
            return 0.0
        k = self._segment(t_ns)
        if k == 0:
            return 0.0
        return (us[k] - us[k - 1]) / ((ts[k] - ts[k - 1]) * 1e-9)
