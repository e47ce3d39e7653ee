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
The timer slack of the node's threads (parameter ``timer_slack``).

Linux lets a timed wait of a normal (SCHED_OTHER) thread expire up to its *timer slack*
late, so that the kernel can serve several wake-ups at once: 50 us by default
(``prctl(2)``, ``PR_SET_TIMERSLACK``; the kernel's ``Documentation/timers/timers-howto``).
Every tick of ``damper_node`` is such a wait (the events executor's timer thread, and the
executor's own wait), so by default each tick, and so each force, comes tens of us after its
time.  A thread created after the call inherits the slack of the thread that creates it:
:meth:`DamperNode.start <damper_ros.ros.node.DamperNode.start>` sets it on the thread that
spins, before the executor starts its timer thread.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys
from typing import Optional

__all__ = ['set_timer_slack', 'timer_slack_ns']

#: prctl(2) options (linux/prctl.h).
_PR_SET_TIMERSLACK = 29
_PR_GET_TIMERSLACK = 30


def _prctl() -> Optional[ctypes._CFuncPtr]:
    if not sys.platform.startswith('linux'):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)
    except OSError:
        return None
    fn = libc.prctl
    fn.restype = ctypes.c_int
    fn.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong]
    return fn


def timer_slack_ns() -> Optional[int]:
    """Return the calling thread's timer slack (ns), or None where it cannot be read."""
    prctl = _prctl()
    if prctl is None:
        return None
    value = prctl(_PR_GET_TIMERSLACK, 0, 0, 0, 0)
    return value if value >= 0 else None


def set_timer_slack(seconds: float) -> Optional[str]:
    """
    Set the calling thread's timer slack to ``seconds`` (0: leave it as it is).

    Return None, or the one-line reason it was not set (not Linux, or refused): the node then
    goes on with the slack it has.
    """
    ns = round(seconds * 1e9)
    if ns <= 0:
        return None
    prctl = _prctl()
    if prctl is None:
        return f'timer_slack: not supported on {sys.platform}; the default slack is kept'
    if prctl(_PR_SET_TIMERSLACK, ns, 0, 0, 0) != 0:
        err = ctypes.get_errno()
        return f'timer_slack: prctl(PR_SET_TIMERSLACK) refused (errno {err}); kept the default'
    return None
