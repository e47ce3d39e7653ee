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
``damper_dyno --live``: a dyno programme played to a running ``damper_node`` over ROS.

The programme's points go out one after another (:class:`ProgrammeSignal`) on
``displacement`` by :class:`damper_ros.ros.rig.RigNode`, sampled on the system clock;
the node's ``force`` messages are recorded with their DDS source timestamps (the node's
system clock, the same clock on one host).  The comparison is the offline model fed the same
samples at their sampling instants (``run_samples``), so a deployed node is judged against
the model, not against a different input.
"""

from __future__ import annotations

from dataclasses import dataclass
import threading
import time
from typing import Optional

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Float64

from .rig import RigNode
from ..core.dyno import Programme, ProgrammeSignal

__all__ = ['LiveRecord', 'play_programme']

#: Seconds the force stream is still recorded after the last sample.
TAIL_S = 0.5


@dataclass
class LiveRecord:
    """What was published (sampling instant ns, m) and received (source stamp ns, N)."""

    signal: ProgrammeSignal
    samples: list[tuple[int, float]]
    forces: list[tuple[int, float]]
    t0_ns: int  # the sampling instant of the first sample


class _ForceRecorder(Node):
    def __init__(self, topic: str, context) -> None:
        super().__init__('damper_dyno_recorder', context=context)
        self.forces: list[tuple[int, float]] = []
        self.sub = self.create_subscription(Float64, topic, self._on_force, 10000)

    def _on_force(self, msg: Float64, info) -> None:
        self.forces.append((info['source_timestamp'], msg.data))


def play_programme(
    programme: Programme,
    rate: float = 1000.0,
    wait_timeout: float = 20.0,
    node_name: str = 'damper_node',
    force_topic: str = 'force',
    args: Optional[list[str]] = None,
) -> LiveRecord:
    """
    Play ``programme`` at ``rate`` Hz to ``node_name``; return what went out and came back.

    Raises ``TimeoutError`` if the node does not subscribe, or publishes no force, within
    ``wait_timeout`` s.
    """
    signal = ProgrammeSignal(programme)
    context = rclpy.Context()
    rclpy.init(args=args, context=context, signal_handler_options=SignalHandlerOptions.NO)
    rig = recorder = None
    executor = SingleThreadedExecutor(context=context)
    stop = threading.Event()
    try:
        rig = RigNode(signal, rate, signal.T, node_name='damper_dyno', context=context)
        recorder = _ForceRecorder(force_topic, context)
        executor.add_node(recorder)

        def spin() -> None:
            while not stop.is_set():
                executor.spin_once(timeout_sec=0.05)

        spinner = threading.Thread(target=spin, daemon=True)
        spinner.start()
        if not rig.wait_for_subscribers([node_name], wait_timeout):
            raise TimeoutError(
                f"no subscriber '{node_name}' on {rig.pub.topic_name} after {wait_timeout:g} s"
            )
        deadline = time.monotonic() + wait_timeout
        while recorder.count_publishers(recorder.sub.topic_name) == 0:
            if time.monotonic() > deadline:
                raise TimeoutError(f'no publisher on {recorder.sub.topic_name} after '
                                   f'{wait_timeout:g} s')
            time.sleep(0.02)
        time.sleep(0.3)  # discovery settles on both sides
        rig.run()
        time.sleep(TAIL_S)
        stop.set()
        spinner.join(timeout=2.0)
        samples = [(t_ns, u) for t_ns, _published, u in rig.record]
        return LiveRecord(signal, samples, list(recorder.forces), samples[0][0])
    finally:
        stop.set()
        executor.shutdown(timeout_sec=1.0)
        for n in (rig, recorder):
            if n is not None:
                n.destroy_node()
        rclpy.try_shutdown(context=context)
