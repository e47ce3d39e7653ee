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


"""The process kit of the benchmarks over DDS: start, stop, CPU, a probe node."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from typing import Callable


def cpu_seconds(pid: int) -> float:
    with open(f'/proc/{pid}/stat', encoding='ascii') as fh:
        fields = fh.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def start_process(args: list[str], env: dict) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, '-m', *args],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def stop_process(proc: subprocess.Popen) -> str:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.stderr.read() if proc.stderr else ''


class Probe:
    """The benchmark's own rclpy node: publishes displacement, records force arrivals."""

    def __init__(self, topic: str = 'force') -> None:
        import rclpy  # noqa: PLC0415
        from rclpy.executors import SingleThreadedExecutor  # noqa: PLC0415
        from std_msgs.msg import Float64  # noqa: PLC0415

        self.rclpy = rclpy
        self.Float64 = Float64
        rclpy.init()
        self.node = rclpy.create_node('damper_bench_probe')
        self.pub = self.node.create_publisher(Float64, 'displacement', 10)
        self.arrivals: list[tuple[int, float]] = []
        self.node.create_subscription(Float64, topic, self._on_force, 100)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)

    def _on_force(self, msg) -> None:
        self.arrivals.append((time.monotonic_ns(), msg.data))

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.005)

    def wait_for(self, cond: Callable[[], bool], timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return cond()

    def cpu_of(self, pid: int, window: float, what: str, timeout: float = 20.0) -> float:
        """
        Return process ``pid``'s CPU over ``window`` s of its stream, % of one core.

        Waits for the stream (200 forces), settles 0.5 s, then keeps the window's arrivals.
        """
        if not self.wait_for(lambda: len(self.arrivals) > 200, timeout):
            raise RuntimeError(f'no stream from {what}')
        self.spin_for(0.5)
        self.arrivals.clear()
        c0, t0 = cpu_seconds(pid), time.monotonic()
        self.spin_for(window)
        return (cpu_seconds(pid) - c0) / (time.monotonic() - t0) * 100

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.rclpy.try_shutdown()


#: damper_node's rows in the CPU tables: the parameters each sets beside the executor.
DAMPER_VARIANTS = {
    'damper': (),
    'damper_e10': ('-p', 'energy_every:=10'),
    'damper_receipt': ('-p', 'input_stamp:=receipt'),
}


def target_command(kind: str, executor: str, extra: tuple[str, ...] = ()) -> list[str]:
    if kind in DAMPER_VARIANTS:
        return ['damper_ros.ros.entry', '--ros-args', '-p', f'executor:={executor}',
                *DAMPER_VARIANTS[kind], *extra]
    if kind == 'nomodel':
        return [
            'benchmarks.peers',
            'no-model',
            '--ros-args',
            '-p',
            f'executor:={executor}',
            *extra,
        ]
    if kind == 'bare3':
        return ['benchmarks.peers', 'bare', '--executor', executor]
    if kind == 'bare1':
        return ['benchmarks.peers', 'bare', '--executor', executor, '--publishers', '1']
    return ['benchmarks.peers', 'relay', '--executor', executor]
