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
Event logs that no peer can drive: at most a few lines per kind of event and window.

A peer that calls ``~/reset`` in a loop, two ``/clock`` publishers, or a storm of parameter
sets would otherwise write a line per event; with the node's stderr on a pipe that nobody
reads, the pipe fills and the node blocks in its next write.  :class:`EventLog` passes the
first ``burst`` lines of a kind per ``window_s`` and counts the rest; the next line of that
kind after the window says how many were suppressed.  A kind is the message with its
numbers taken out, so "model translated by 0.02 m" and "... by 0.03 m" are one kind.
No rclpy; the caller gives the clock (the node: the steady clock, as sim time may stop).
"""

from __future__ import annotations

import re
from typing import Callable

__all__ = ['EventLog']

_NUMBER = re.compile(r'[-+]?\d[\d.]*(e[-+]?\d+)?')


class EventLog:
    """A rate limit in front of ``sink(level, message)``, per kind of message."""

    def __init__(self, sink: Callable[[int, str], None], now_s: Callable[[], float],
                 burst: int = 5, window_s: float = 10.0) -> None:
        self.sink, self.now_s = sink, now_s
        self.burst, self.window_s = burst, window_s
        self._kinds: dict[str, list] = {}  # kind -> [window start, passed, suppressed]
        self.suppressed = 0  # every line held back, for diagnostics

    def __call__(self, level: int, message: str) -> None:
        """Log ``message`` at ``level`` unless its kind has had ``burst`` lines this window."""
        kind = _NUMBER.sub('#', message)
        now = self.now_s()
        state = self._kinds.get(kind)
        if state is None or now - state[0] >= self.window_s:
            held = state[2] if state is not None else 0
            if held:
                message += f' ({held} more like it in the last {now - state[0]:.0f} s not logged)'
            if len(self._kinds) > 1000:  # a bound on the kinds kept
                self._kinds.clear()
            self._kinds[kind] = [now, 1, 0]
            self.sink(level, message)
        elif state[1] < self.burst:
            state[1] += 1
            self.sink(level, message)
        else:
            state[2] += 1
            self.suppressed += 1
