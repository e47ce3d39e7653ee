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

Waits until ``damper_node`` subscribes to ``displacement`` (``--wait-for``
names the nodes to wait for), then publishes ``u_m(t)`` of the
chosen case (std_msgs/Float64, m) at ``--rate`` Hz for the case's ``T`` (or
``--duration``) and exits 0.  Ctrl-C or SIGTERM also exit 0.

It paces itself with a sleep loop instead of an executor timer: a publisher
needs no executor, and a 1 kHz rclpy timer costs a large share of a core.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Optional

import rclpy
from rclpy.executors import ExternalShutdownException
# rclpy exports no public name for the error publish() raises once a signal shut the context
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from std_msgs.msg import Float64

from ..core.cases import CASES

__all__ = ['RigNode', 'main']


class RigNode(Node):
    """Publishes ``u_m(t)`` of a case; ``t`` on the monotonic clock since ``run``."""

    def __init__(self, case: int, rate: float, duration: Optional[float] = None) -> None:
        super().__init__('damper_rig')
        self.case = CASES[case]
        self.rate = rate
        self.duration = self.case.T if duration is None else duration
        # a deep reliable history, so a descheduled reader does not lose samples at high rates
        self.pub = self.create_publisher(Float64, 'displacement', 10000)
        self.sent = 0

    def wait_for_subscribers(self, node_names: list[str], timeout: float) -> bool:
        """Wait until every node in ``node_names`` subscribes to ``displacement`` (empty: any)."""
        deadline = time.monotonic() + timeout
        while self.context.ok() and time.monotonic() < deadline:
            subs = {s.node_name for s in self.get_subscriptions_info_by_topic(self.pub.topic_name)}
            if (subs and not node_names) or (node_names and set(node_names) <= subs):
                return True
            time.sleep(0.02)
        return False

    def run(self) -> None:
        msg = Float64()
        period = 1.0 / self.rate
        start = time.monotonic()
        self.get_logger().info(
            f'publishing Case {self.case.number} at {self.rate:g} Hz for {self.duration:g} s'
        )
        k = 0
        while self.context.ok():
            t = k * period
            if t > self.duration:
                break
            delay = start + t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            msg.data = self.case.u_m(t)
            try:
                self.pub.publish(msg)
            except _rclpy.RCLError:
                if self.context.ok():
                    raise
                break  # a signal shut the context down: a clean stop
            self.sent += 1
            k += 1


def main(args: Optional[list[str]] = None) -> int:
    argv = sys.argv[1:] if args is None else args
    own_args = rclpy.utilities.remove_ros_args(['damper_rig', *argv])[1:]
    ap = argparse.ArgumentParser(prog='damper_rig', description=__doc__.strip().splitlines()[0])
    ap.add_argument('--case', type=int, default=2, choices=sorted(CASES))
    ap.add_argument('--rate', type=float, default=1000.0, help='samples per second (default 1000)')
    ap.add_argument('--duration', type=float, default=None, help="seconds (default: the case's T)")
    ap.add_argument(
        '--wait-for',
        default='damper_node',
        help="comma-separated subscriber node names to wait for ('' = any subscriber)",
    )
    ap.add_argument('--wait-timeout', type=float, default=20.0, help='seconds to wait for it')
    ap.add_argument(
        '--settle',
        type=float,
        default=0.3,
        help='seconds to wait after that, for discovery to settle on both sides',
    )
    opts = ap.parse_args(own_args)
    rclpy.init(args=['damper_rig', *argv])
    node = None
    try:
        node = RigNode(opts.case, opts.rate, opts.duration)
        names = [n for n in opts.wait_for.split(',') if n]
        if not node.wait_for_subscribers(names, opts.wait_timeout):
            if node.context.ok():
                node.get_logger().warning(
                    f"no subscriber '{opts.wait_for}' after {opts.wait_timeout:g} s; "
                    'publishing anyway'
                )
        time.sleep(opts.settle)
        node.run()
        node.get_logger().info(f'done: {node.sent} samples published')
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
