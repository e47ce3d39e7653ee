"""``damper_rig``: a stand-in test rig publishing one of the paper's inputs on ``displacement``.

    damper_rig --case 2 --rate 1000

Waits until something subscribes to ``displacement``, then publishes
``u_m(t)`` of the chosen case (std_msgs/Float64, m) at ``--rate`` Hz for the
case's ``T`` (or ``--duration``) and exits 0.  Ctrl-C or SIGTERM also exit 0.
"""

from __future__ import annotations

import argparse
import sys
from typing import Optional

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Float64

from .cases import CASES

__all__ = ["RigNode", "main"]


class RigNode(Node):
    """Publishes ``u_m(t)`` of a case, with ``t`` from the node clock since the first subscriber."""

    def __init__(self, case: int, rate: float, duration: Optional[float] = None,
                 wait_for_subscriber: float = 10.0) -> None:
        super().__init__("damper_rig")
        self.case = CASES[case]
        self.duration = self.case.T if duration is None else duration
        self.pub = self.create_publisher(Float64, "displacement", 10)
        self._msg = Float64()
        self._t0: Optional[int] = None
        self._created = self.get_clock().now().nanoseconds
        self._wait_ns = int(wait_for_subscriber * 1e9)
        self.sent = 0
        self.done = False
        self.timer = self.create_timer(1.0 / rate, self._on_timer)

    def _on_timer(self) -> None:
        now = self.get_clock().now().nanoseconds
        if self._t0 is None:
            if self.pub.get_subscription_count() == 0 and now - self._created < self._wait_ns:
                return
            self._t0 = now
            self.get_logger().info(f"publishing Case {self.case.number} for {self.duration:g} s")
        t = (now - self._t0) * 1e-9
        if t > self.duration:
            self.done = True
            return
        self._msg.data = self.case.u_m(t)
        self.pub.publish(self._msg)
        self.sent += 1


def main(args: Optional[list[str]] = None) -> int:
    argv = sys.argv[1:] if args is None else args
    ros_args = rclpy.utilities.remove_ros_args(["damper_rig", *argv])[1:]
    ap = argparse.ArgumentParser(prog="damper_rig", description=__doc__.splitlines()[0])
    ap.add_argument("--case", type=int, default=2, choices=sorted(CASES))
    ap.add_argument("--rate", type=float, default=1000.0, help="samples per second (default 1000)")
    ap.add_argument("--duration", type=float, default=None, help="seconds (default: the case's T)")
    opts = ap.parse_args(ros_args)
    rclpy.init(args=["damper_rig", *argv])
    node = None
    try:
        node = RigNode(opts.case, opts.rate, opts.duration)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and not node.done:
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
