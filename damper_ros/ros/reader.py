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
A subscription that the node drains itself: each message with its DDS message info.

The input stamps (``input_stamp`` clock and source) need each message's source timestamp
and publication sequence number.  rclpy hands them to a subscription callback that takes a
second argument, with the SingleThreadedExecutor; with the EventsExecutor of the Jazzy
wheels such a callback raises ``SystemError: null argument to internal routine``.  A
:class:`Reader` is an rcl subscription that no executor sees: the node takes its messages
(``take_message`` gives the message and its info, as the executors do) from its tick, so one
code path serves both executors and a tick takes all its samples in one loop.

A reader takes the serialized bytes, never a message object: :func:`joint_state_of` reads
a JointState in place (:mod:`damper_ros.core.jointstate`: a message of thousands of joints
costs microseconds instead of rclpy's milliseconds of building every name), and
:func:`float64_of` a Float64's double (:mod:`damper_ros.core.cdr`), sparing rclpy's
message object at every sample.
"""

from __future__ import annotations

import math
import time
from typing import Any, Iterator

from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.type_support import check_is_valid_msg_type

from ._rclpy_compat import rcl_subscription
from ..core.cdr import float64_value
from ..core.jointstate import JointStateReader, JointStateView

__all__ = ['float64_of', 'joint_state_of', 'Reader']


class Reader:
    """An rcl subscription on ``topic`` (resolved and remapped as any) outside the executor."""

    def __init__(self, node: Node, msg_type: Any, topic: str, qos: QoSProfile) -> None:
        check_is_valid_msg_type(msg_type)
        self.msg_type = msg_type
        self.handle = rcl_subscription(node, msg_type, topic, qos)
        self.topic_name = self.handle.get_topic_name()

    def take(self, limit: int, budget_s: float) -> Iterator[tuple[Any, dict]]:
        """
        Yield waiting messages with their info (``source_timestamp``, ...), oldest first.

        At most ``limit`` of them, and none after ``budget_s`` of taking: the bounds keep the
        executor's loop, and so a stop request, within reach when messages come faster than
        they are taken (a JointState of thousands of joints); the rest wait in the queue for
        the next call, their receipt stamps kept by DDS.
        """
        take, msg_type = self.handle.take_message, self.msg_type
        deadline = time.monotonic() + budget_s
        for _ in range(limit):
            if time.monotonic() > deadline:
                return
            with self.handle:
                taken = take(msg_type, True)  # the serialized bytes
            if taken is None:
                return
            yield taken

    def get_publisher_count(self) -> int:
        """Return the number of matched publishers."""
        with self.handle:
            return self.handle.get_publisher_count()

    def destroy(self) -> None:
        """Destroy the rcl subscription (before its node)."""
        self.handle.destroy_when_not_in_use()


def joint_state_of(msg: Any, reader: JointStateReader) -> JointStateView:
    """
    Return the stamp, names and positions of a JointState: its bytes read in place, or a message.

    Bytes the in-place reader does not read (a big-endian writer) are deserialised by rclpy;
    bytes neither reads give a view whose lengths differ, which the stepper rejects and
    counts as a malformed message.
    """
    if isinstance(msg, (bytes, bytearray, memoryview)):
        try:
            return reader.read(bytes(msg))
        except ValueError:
            from rclpy.serialization import deserialize_message  # noqa: PLC0415
            from sensor_msgs.msg import JointState  # noqa: PLC0415

            try:
                msg = deserialize_message(bytes(msg), JointState)
            except Exception:  # noqa: BLE001 - whatever rclpy raises for bytes it cannot read
                return JointStateView(0, 0, (), (0.0,))
    stamp = msg.header.stamp
    return JointStateView(stamp.sec, stamp.nanosec, msg.name, msg.position)


def float64_of(msg: Any) -> float:
    """
    Return the ``data`` of a Float64: its bytes read in place, or a message's.

    Bytes that are no classic CDR Float64 (another representation) are deserialised by
    rclpy; bytes neither reads give NaN, which the stepper refuses and counts as non-finite.
    """
    if not isinstance(msg, (bytes, bytearray, memoryview)):
        return msg.data
    try:
        return float64_value(bytes(msg))
    except ValueError:
        from rclpy.serialization import deserialize_message  # noqa: PLC0415
        from std_msgs.msg import Float64  # noqa: PLC0415

        try:
            return deserialize_message(bytes(msg), Float64).data
        except Exception:  # noqa: BLE001 - whatever rclpy raises for bytes it cannot read
            return math.nan
