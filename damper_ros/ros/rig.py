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
``damper_rig``: a stand-in test rig publishing one of the paper's inputs on ``displacement``.

    damper_rig --case 2 --rate 1000

Waits until ``damper_node`` subscribes (``--wait-for`` names the nodes to wait for), then
publishes ``u_m(t)`` of the chosen case at ``--rate`` Hz for the case's ``T`` (or
``--duration``) and exits 0.  Ctrl-C or SIGTERM also exit 0.

As a rig controller does, it samples on its own clock: sample k is ``u_m(k / rate)``, taken
at the instant ``start + k / rate`` of the system clock, and published then or later:

* ``--late-share 0.05 --late-max 0.002``: that share of the samples is published after an
  extra random delay of up to that many seconds (and the ones after it wait for it);
* ``--stall-every 0.2 --stall 0.03``: the controller stalls, then publishes its backlog;
* ``--irregular``: no sample clock: each sample is taken when it is published, at random
  intervals of 0.3 to 1.7 periods (what ``input_stamp: clock`` must refuse);
* ``--pause 1.0:0.2``: at 1.0 s the controller stops sampling for 0.2 s, then samples on
  at a new phase;
* ``--rate-error 0.01``: its oscillator runs 1 % fast: it samples at 1.01 times ``--rate``
  while it believes it samples at ``--rate`` (its signal's time runs fast too);
* ``--header-offset 0.2``, ``--header-step 1.0:1.0``, ``--header-skew 0.01`` (JointState):
  its ``header.stamp`` clock is 0.2 s ahead, steps 1 s forward at 1.0 s, runs 1 % fast.

``--type joint_state`` publishes sensor_msgs/JointState on ``joint_states`` (``--joint``,
``header.stamp`` the sampling instant), as ros2_control's joint_state_broadcaster does;
the default is std_msgs/Float64 (m) on ``displacement``.  A vehicle: ``--joint fl,fr,rl,rr
--case 1,2,3,2 --scale 1,1,1,0.5`` publishes four joints in one message, each its own
case times its own scale (one case or scale: the same for all).  ``--record FILE`` writes
the sampling instants (ns, system clock), the values (m) it published (a column per joint)
and the instant of each publish call, as CSV (:mod:`damper_ros.core.rigrecord`), for
comparisons.

``--priority 50`` runs it under the real-time policy SCHED_FIFO at that priority, as a HIL
controller runs (root or CAP_SYS_NICE; refused, it says so in one line and goes on at normal
priority): beside a busy core, a rig at normal priority wakes up to milliseconds late, and
a sample published that late is stamped that late.

It paces itself with a sleep loop (spinning the last 0.3 ms, so that a sample goes out
within microseconds of its instant, as a hardware-clocked controller's does; each value and
message is made before its instant, so that the instant is followed by the publish call
alone, and after an idle stretch, as at 100 Hz, one message on its hidden ``~/_warmup``
topic warms the publish path 0.5 ms before the instant) instead of an executor timer: a
publisher needs no executor, and a 1 kHz rclpy timer costs a large share of a core.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import sys
import time
from typing import Iterator, Optional

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
# rclpy exports no public name for the error publish() raises once a signal shut the context
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from ._rclpy_compat import RCLError
from .entry import finish, StopRequest
from ..core.cases import CASES
from ..core.rigrecord import write_rig_record
from ..tools.common import summary

__all__ = ['RigNode', 'Schedule', 'main']

#: The last stretch before a publication instant is spun, not slept (s).
SPIN_S = 0.0003
#: The first sampling instant lies this far after the start (s): the first sample, as every
#: later one, is made before its instant and published at it, by the spin, after the warm-up.
START_S = 0.002
#: Before an instant that follows an idle stretch of more than twice this (s), the publish
#: path is warmed this long before the instant by one message on the rig's own hidden topic
#: ``~/_warmup``.  After a 10 ms sleep the cache is cold: a publish call takes 110-320 us
#: (median 184), 55-160 us (median 99) with the warm-up, and the sample's DDS source stamp
#: falls inside the call.  In 20 quiet HIL 100 Hz runs each, the first sample was stamped
#: 41-151 us after its instant without it and 5-44 us with it (a model step is 100 us).  At
#: 1 kHz such a stretch comes only before the first sample and after a pause.
WARM_S = 0.0005
#: Before it exits, the rig waits up to this long (s) for its reliable subscribers to
#: acknowledge every sample: a writer destroyed with samples unacknowledged drops them, so
#: the last samples of a run may never reach a subscriber whose process was descheduled.
ACK_WAIT_S = 2.0


class Schedule:
    """
    When each sample is taken and published, in seconds since the start.

    :meth:`times` yields ``(t_sample, t_publish)``: regular samples at ``k / rate`` (or, with
    ``irregular``, at random intervals and published at once), some published late, and the
    backlog of each stall published at its end.  Publication keeps the sample order.
    """

    def __init__(self, rate: float, late_share: float = 0.0, late_max: float = 0.0,
                 stall_every: float = 0.0, stall: float = 0.0, irregular: bool = False,
                 seed: int = 0, pause: tuple[float, float] = (0.0, 0.0),
                 rate_error: float = 0.0) -> None:
        self.period = 1.0 / (rate * (1.0 + rate_error))  # the real one: a fast oscillator's
        self.time_scale = 1.0 + rate_error  # its own time per real second
        self.late_share, self.late_max = late_share, late_max
        self.stall_every, self.stall = stall_every, stall
        self.irregular = irregular
        self.pause = pause
        self.rng = random.Random(seed)

    def times(self) -> Iterator[tuple[float, float]]:
        t, last_pub, k = 0.0, 0.0, 0
        at, length = self.pause
        while True:
            if self.irregular:
                t = t + self.rng.uniform(0.3, 1.7) * self.period if k else 0.0
            else:
                t = k * self.period
                if length and t >= at:  # sampling stopped, then goes on at a new phase
                    t += length
            pub = t
            if self.late_share and self.rng.random() < self.late_share:
                pub += self.rng.uniform(0.0, self.late_max)
            if self.stall_every and self.stall:
                phase = t % self.stall_every
                if phase > self.stall_every - self.stall:  # inside a stall: wait for its end
                    pub = max(pub, t - phase + self.stall_every)
            last_pub = max(pub, last_pub)
            yield t, last_pub
            k += 1


class HeaderClock:
    """The clock a JointState's ``header.stamp`` is read from: the system's, or off it."""

    def __init__(self, offset: float = 0.0, step: tuple[float, float] = (0.0, 0.0),
                 skew: float = 0.0) -> None:
        self.offset, self.step, self.skew = offset, step, skew

    def stamp(self, t_ns: int) -> int:
        """Return the header stamp of the instant ``t_ns`` after the start, ns after it."""
        at, size = self.step
        off = self.offset + (size if size and t_ns >= at * 1e9 else 0.0)
        return t_ns + round(t_ns * self.skew + off * 1e9)


class RigNode(Node):
    """Publishes ``u_m(t)`` of a case on the system clock, by a :class:`Schedule`."""

    def __init__(self, case, rate: float, duration: Optional[float] = None,
                 schedule: Optional[Schedule] = None, msg_type: str = 'float64',
                 joint: str = 'damper', node_name: str = 'damper_rig',
                 context=None, scale: Optional[list[float]] = None) -> None:
        super().__init__(node_name, context=context)
        # a case number, or any signal with u_m(t) (m), T (s) and a title
        cases = list(case) if isinstance(case, (list, tuple)) else [case]
        self.cases = [CASES[c] if isinstance(c, int) else c for c in cases]
        self.case = self.cases[0]
        self.joints = joint.split(',')
        self.scale = list(scale or [1.0])
        if len(self.cases) == 1:
            self.cases *= len(self.joints)
        if len(self.scale) == 1:
            self.scale *= len(self.joints)
        if len(self.cases) != len(self.joints) or len(self.scale) != len(self.joints):
            raise ValueError(f'{len(self.cases)} cases and {len(self.scale)} scales for '
                             f'{len(self.joints)} joints: give one, or one per joint')
        self.rate = rate
        self.duration = min(c.T for c in self.cases) if duration is None else duration
        self.schedule = schedule or Schedule(rate)
        self.header = HeaderClock()
        self.joint_state = msg_type == 'joint_state'
        self.joint = joint
        # a deep reliable history, so a descheduled reader does not lose samples at high rates
        self.pub = (
            self.create_publisher(JointState, 'joint_states', 10000)
            if self.joint_state
            else self.create_publisher(Float64, 'displacement', 10000)
        )
        self.warm = self.create_publisher(JointState if self.joint_state else Float64,
                                          '~/_warmup', 1)
        self.sent = 0
        # (sampling instant ns, publish call ns, u_m m of each joint): core/rigrecord.py
        self.record: list[tuple] = []
        self.stop: Optional[StopRequest] = None

    def running(self) -> bool:
        """Return False once a stop was requested (SIGINT, SIGTERM) or the context is down."""
        return self.context.ok() and not (self.stop is not None and self.stop.requested)

    def wait_for_subscribers(self, node_names: list[str], timeout: float) -> bool:
        """Wait until every node in ``node_names`` subscribes to the topic (empty: any)."""
        deadline = time.monotonic() + timeout
        while self.running() and time.monotonic() < deadline:
            subs = {s.node_name for s in self.get_subscriptions_info_by_topic(self.pub.topic_name)}
            if (subs and not node_names) or (node_names and set(node_names) <= subs):
                return True
            time.sleep(0.02)
        return False

    def run(self) -> None:
        if self.joint_state:
            msg = JointState(name=self.joints, position=[0.0] * len(self.joints))
        else:
            msg = Float64()
        what = ', '.join(dict.fromkeys(f'Case {c.number}' if hasattr(c, 'number') else c.title
                                       for c in self.cases))
        self.get_logger().info(f'publishing {what} at {self.rate:g} Hz for {self.duration:g} s')
        mono0, wall0 = time.monotonic() + START_S, time.time_ns() + round(START_S * 1e9)
        for t, t_pub in self.schedule.times():
            if t > self.duration or not self.running():
                break
            stamp_ns = wall0 + round(t * 1e9)
            if not self.schedule.irregular:  # sampled on the clock: the message is ready
                us = self._fill(msg, t * self.schedule.time_scale, stamp_ns - wall0, wall0)
            due = mono0 + t_pub
            delay = due - time.monotonic()
            if delay > 2 * WARM_S:  # an idle stretch: warm the publish path just before
                time.sleep(delay - WARM_S)
                self.warm.publish(msg)
                delay = due - time.monotonic()
            if delay > SPIN_S:
                time.sleep(delay - SPIN_S)
            while time.monotonic() < due:  # the last stretch spun: sleep overshoots by 50-100 us
                pass
            if self.schedule.irregular:  # sampled as it is published
                stamp_ns = time.time_ns()
                us = self._fill(msg, max(0.0, (stamp_ns - wall0) * 1e-9), stamp_ns - wall0, wall0)
            published_ns = time.time_ns()
            try:
                self.pub.publish(msg)
            except RCLError:
                if self.context.ok():
                    raise
                break  # a signal shut the context down: a clean stop
            self.record.append((stamp_ns, published_ns, *us))
            self.sent += 1

    def _fill(self, msg, t_case: float, since_ns: int, wall0: int) -> list[float]:
        """Write sample ``t_case`` (s, the programme's time) into ``msg``; return its values."""
        us = [k * c.u_m(t_case) for c, k in zip(self.cases, self.scale)]
        if self.joint_state:
            header_ns = self.header.stamp(since_ns) + wall0
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(header_ns, 1_000_000_000)
            msg.position = us
        else:
            msg.data = us[0]
        return us


def _cases(text: str) -> list[int]:
    """Parse ``--case``: case numbers, comma-separated."""
    try:
        out = [int(x) for x in text.split(',')]
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r}: case numbers, e.g. 2 or 1,2,3,2') from None
    if not out or any(c not in CASES for c in out):
        raise argparse.ArgumentTypeError(f"{text!r}: the cases are {', '.join(map(str, CASES))}")
    return out


def _floats(text: str) -> list[float]:
    """Parse a comma-separated list of finite numbers."""
    try:
        out = [float(x) for x in text.split(',')]
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r}: numbers, e.g. 1 or 1,0.5') from None
    if not all(math.isfinite(x) for x in out):
        raise argparse.ArgumentTypeError(f'{text!r}: finite numbers expected')
    return out


def _pair(text: str) -> tuple[float, float]:
    """Parse ``A:B`` (two numbers of seconds)."""
    try:
        a, b = (float(x) for x in text.split(':'))
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r}: expected two numbers as A:B') from None
    return a, b


def _priority(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= 99:
        raise argparse.ArgumentTypeError(f'{text!r}: expected a priority 0-99 (0: off)')
    return value


def real_time(priority: int) -> Optional[str]:
    """
    Run this thread, and the threads it starts, under SCHED_FIFO at ``priority`` (0: leave).

    Return None, or the one-line reason it was refused.
    """
    if not priority:
        return None
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        return (f'--priority {priority}: {exc.strerror or exc} (needs root or CAP_SYS_NICE); '
                'going on at normal priority')
    return None


def build_parser() -> argparse.ArgumentParser:
    """Return the command line of ``damper_rig`` (its ``--help``)."""
    ap = argparse.ArgumentParser(prog='damper_rig', description=summary(__doc__),
                                 epilog='ROS arguments follow --ros-args (e.g. -r __ns:=/rig).')
    ap.add_argument('--case', type=_cases, default=[2], metavar='N[,N...]',
                    help="the paper's input u_m(t) of Section 4, 1-3; one per joint with "
                    'several --joint (default 2)')
    ap.add_argument('--rate', type=float, default=1000.0, metavar='HZ',
                    help='samples per second (default %(default)s)')
    ap.add_argument('--duration', type=float, default=None, metavar='S',
                    help="seconds to publish (default: the case's T)")
    ap.add_argument('--type', default='float64', choices=('float64', 'joint_state'),
                    help='std_msgs/Float64 on displacement, or sensor_msgs/JointState on '
                    'joint_states (default %(default)s)')
    ap.add_argument('--scale', type=_floats, default=[1.0], metavar='K[,K...]',
                    help='u_m times this; one per joint with several --joint (default 1)')
    ap.add_argument('--joint', default='damper', metavar='NAME[,NAME...]',
                    help='the JointState entry, or entries (one message; default %(default)s)')
    ap.add_argument('--late-share', type=float, default=0.0, metavar='SHARE',
                    help='share of the samples published late, 0-1 (default %(default)s)')
    ap.add_argument('--late-max', type=float, default=0.002, metavar='S',
                    help='seconds: the largest extra delay of a late sample (default %(default)s)')
    ap.add_argument('--stall-every', type=float, default=0.0, metavar='S',
                    help='seconds between stalls of the publisher (default %(default)s: none)')
    ap.add_argument('--stall', type=float, default=0.0, metavar='S',
                    help='seconds each stall lasts; its backlog is published at its end '
                    '(default %(default)s)')
    ap.add_argument('--irregular', action='store_true',
                    help='no sample clock: samples at random intervals, taken as published')
    ap.add_argument('--seed', type=int, default=0,
                    help='of the random delays (default %(default)s)')
    ap.add_argument('--pause', type=_pair, default=(0.0, 0.0), metavar='AT:LEN',
                    help='seconds: stop sampling at AT for LEN, then sample on at a new phase '
                    '(default none)')
    ap.add_argument('--rate-error', type=float, default=0.0, metavar='SHARE',
                    help="its oscillator's error: 0.01 samples 1 %% faster than --rate "
                    '(default %(default)s)')
    ap.add_argument('--header-offset', type=float, default=0.0, metavar='S',
                    help='seconds its JointState header clock is ahead (default %(default)s)')
    ap.add_argument('--header-step', type=_pair, default=(0.0, 0.0), metavar='AT:SIZE',
                    help='seconds: its header clock steps by SIZE at AT (default none)')
    ap.add_argument('--header-skew', type=float, default=0.0, metavar='SHARE',
                    help='its header clock runs this much fast: 0.01 is 1 %% '
                    '(default %(default)s)')
    ap.add_argument('--priority', type=_priority, default=0, metavar='N',
                    help='run under SCHED_FIFO at this priority, 1-99 (default 0: the normal '
                    'policy)')
    ap.add_argument('--record', default=None, metavar='FILE',
                    help='write what it published as CSV: the sampling instant (ns), u_m '
                    '(m, a column per joint), the publish call (ns) (default: none)')
    ap.add_argument('--wait-for', default='damper_node', metavar='NAMES',
                    help="comma-separated subscriber node names to wait for ('' = any "
                    'subscriber; default %(default)s)')
    ap.add_argument('--wait-timeout', type=float, default=20.0, metavar='S',
                    help='seconds to wait for them (default %(default)s)')
    ap.add_argument('--settle', type=float, default=0.3, metavar='S',
                    help='seconds to wait after that, for discovery to settle on both sides '
                    '(default %(default)s)')
    return ap


def main(args: Optional[list[str]] = None) -> int:
    argv = sys.argv[1:] if args is None else args
    own_args = rclpy.utilities.remove_ros_args(['damper_rig', *argv])[1:]
    ap = build_parser()
    opts = ap.parse_args(own_args)
    joints = len(opts.joint.split(','))
    for flag, values in (('--case', opts.case), ('--scale', opts.scale)):
        if len(values) not in (1, joints):
            ap.error(f'{flag}: {len(values)} values for {joints} joints (give one, or one per '
                     'joint)')
    schedule = Schedule(opts.rate, opts.late_share, opts.late_max, opts.stall_every, opts.stall,
                        opts.irregular, opts.seed, opts.pause, opts.rate_error)
    # our handler, not rclpy's: rclpy's shuts the context down at once, and a log line being
    # written at that moment fails to reach /rosout ("publisher's context is invalid")
    stop = StopRequest()
    refused = real_time(opts.priority)  # before rclpy starts the DDS threads: they inherit it
    if refused:
        print(f'damper_rig: {refused}', file=sys.stderr)
    rclpy.init(args=['damper_rig', *argv], signal_handler_options=SignalHandlerOptions.NO)
    node = None
    done = False
    try:
        node = RigNode(opts.case, opts.rate, opts.duration, schedule, opts.type, opts.joint,
                       scale=opts.scale)
        node.header = HeaderClock(opts.header_offset, opts.header_step, opts.header_skew)
        node.stop = stop
        names = [n for n in opts.wait_for.split(',') if n]
        if not node.wait_for_subscribers(names, opts.wait_timeout):
            if node.context.ok():
                node.get_logger().warning(
                    f"no subscriber '{opts.wait_for}' after {opts.wait_timeout:g} s; "
                    'publishing anyway'
                )
        time.sleep(opts.settle)
        node.run()
        if node.running():
            if not node.pub.wait_for_all_acked(Duration(seconds=ACK_WAIT_S)):
                node.get_logger().warning(
                    f'not every sample acknowledged by the subscribers within {ACK_WAIT_S:g} s')
            node.get_logger().info(f'done: {node.sent} samples published')
            done = True
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if not done:  # stopped by a signal
            print(f'damper_rig: stopped: {node.sent if node else 0} samples published',
                  file=sys.stderr)
        if node is not None:
            if opts.record:
                write_rig_record(opts.record,
                                 node.joints if len(node.joints) > 1 else ['u_m'], node.record)
        finish(node, stop)
    return 0


if __name__ == '__main__':
    sys.exit(main())
