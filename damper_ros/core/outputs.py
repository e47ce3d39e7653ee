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
What the node's adapter decides about its outputs, on the node's clock; no ROS here.

* :func:`frame`: one :class:`~damper_ros.core.stream.Output` as the topics carry it: F_d
  (2.9) on ``force``, the energies (3.5) on every ``energy_every``-th output, and the force
  on the rod (-F_d: the damper resists the rod's motion) stamped with the force's model time
  for the WrenchStamped and the effort command.
* :func:`receipt_ns`: a sample's receipt time: the DDS receipt (the system clock's, as ROS
  time is without sim time), or the node's now with sim time (/clock time has no DDS
  stamp).
* :class:`DiagnosticsSchedule`: when ``/diagnostics`` is due: at once, then every
  ``diagnostics_period``, and at once after the clock goes back (a bag replayed again).
* :class:`ClockWatchdog`: with sim time, a state machine over the steady clock that says
  when ``/clock`` stops (nothing else runs then: no tick, no sample is stepped).
"""

from __future__ import annotations

from typing import Callable, NamedTuple, Optional

from .stream import OK, Output, WARN

__all__ = ['ClockWatchdog', 'DiagnosticsSchedule', 'energies_due', 'Frame', 'frame',
           'receipt_ns', 'stamp_of', 'STOPPED_CLOCK']

_NS = 1_000_000_000

#: The status prefix and log line while /clock does not advance under use_sim_time.
STOPPED_CLOCK = 'no /clock: use_sim_time is true and the clock does not advance'


class Frame(NamedTuple):
    """One output as published."""

    F: float  # F_d of (2.9), N: positive while extending (a resistance)
    E_u: float  # E of (3.5), upper sub-piston, J
    E_l: float  # E of (3.5), lower sub-piston, J
    energies: bool  # this output carries the energies (every energy_every-th)
    rod: float  # the force on the rod, -F_d, N (WrenchStamped axis, effort command)
    sec: int  # the force's model time, s part (builtin_interfaces/Time)
    nanosec: int  # and its ns part, [0, 1e9)


def energies_due(published: int, energy_every: int) -> bool:
    """Return True if the ``published``-th output (from 1) carries the energies."""
    return (published - 1) % energy_every == 0


def stamp_of(t_ns: int) -> tuple[int, int]:
    """Return a model time (ns) as builtin_interfaces/Time's (sec, nanosec)."""
    return divmod(t_ns, _NS)


def frame(out: Output, published: int, energy_every: int) -> Frame:
    """Return output ``out``, the ``published``-th (from 1), as the topics carry it."""
    sec, nanosec = stamp_of(out.t_ns)
    return Frame(out.F, out.E_u, out.E_l, energies_due(published, energy_every), -out.F, sec,
                 nanosec)


def receipt_ns(received_ns: int, now_ns: int, sim_time: bool) -> int:
    """Return a sample's receipt time on the node's clock (0 from DDS: none, now instead)."""
    if sim_time:
        return now_ns
    return received_ns or now_ns


class DiagnosticsSchedule:
    """When ``/diagnostics`` is due: at once, every period, at once after the clock steps back."""

    def __init__(self, period_s: float) -> None:
        self.period_ns = int(period_s * _NS)
        self.next_ns: Optional[int] = None  # None: the first call is due

    def due(self, now_ns: int) -> bool:
        """Return True if diagnostics are due at ``now_ns`` (and schedule the next)."""
        nxt = self.next_ns
        if nxt is None or now_ns >= nxt or now_ns < nxt - self.period_ns:
            self.next_ns = now_ns + self.period_ns
            return True
        return False


class ClockWatchdog:
    """
    With sim time: is ``/clock`` advancing?  Checked every diagnostics period (steady clock).

    States ``advancing`` and ``stopped``; :meth:`check` moves between them
    (:meth:`_stop`, :meth:`_advance`), each transition logged once with its reason and kept
    in :attr:`last_transition` for diagnostics.
    """

    def __init__(self, log: Callable[[int, str], None]) -> None:
        self.state = 'advancing'
        self.last_transition = 'advancing: the node started'
        self._log = log
        self._seen: Optional[int] = None

    def check(self, now_ns: int) -> Optional[str]:
        """Return the status prefix while the clock is stopped (None while it advances)."""
        seen, self._seen = self._seen, now_ns
        if seen is not None and now_ns == seen:
            if self.state != 'stopped':
                self._stop()
            return STOPPED_CLOCK
        if self.state != 'advancing':
            self._advance()
        return None

    def _stop(self) -> None:
        self.state = 'stopped'
        self.last_transition = ('advancing -> stopped: /clock did not advance for a '
                                'diagnostics period')
        self._log(WARN, f'{STOPPED_CLOCK}; nothing is stepped or published until it does')

    def _advance(self) -> None:
        self.state = 'advancing'
        self.last_transition = 'stopped -> advancing: /clock advances again'
        self._log(OK, '/clock advances again')
