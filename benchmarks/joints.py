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


"""A JointState of 10,000 joints: read in place against rclpy, and the node over DDS."""

from __future__ import annotations

import math
import signal
import time

from .processes import start_process
from .report import Table

JOINTS = 10_000
JOINT = 7777


def _rss_mib(pid: int) -> float:
    with open(f'/proc/{pid}/status', encoding='ascii') as fh:
        kb = next(int(line.split()[1]) for line in fh if line.startswith('VmRSS'))
    return kb / 1024


def _message():
    from sensor_msgs.msg import JointState  # noqa: PLC0415

    return JointState(name=[f'j{k}' for k in range(JOINTS)], position=[0.0] * JOINTS)


def _read_rates(table: Table) -> None:
    """Time the in-place reader against rclpy's deserialisation of the same bytes."""
    from rclpy.serialization import deserialize_message, serialize_message  # noqa: PLC0415
    from sensor_msgs.msg import JointState  # noqa: PLC0415

    from damper_ros.core.jointstate import JointStateReader  # noqa: PLC0415

    raw = serialize_message(_message())
    reader = JointStateReader()
    reader.read(raw)
    times = {}
    for name, fn, n in (('in place (JointStateReader)', lambda: reader.read(raw).position[JOINT],
                         2000),
                        ('peer: rclpy deserialize_message', lambda: deserialize_message(
                            raw, JointState).position[JOINT], 100)):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        times[name] = (time.perf_counter() - t) / n
        table.rows.append([f'read one message, {name}', f'{JOINTS} joints, {len(raw)} bytes',
                           f'{times[name] * 1e6:.1f} us', '', ''])
    ratio = times['peer: rclpy deserialize_message'] / times['in place (JointStateReader)']
    table.target('a 10k-joint message read at least 20x faster than rclpy deserialises it',
                 f'{ratio:.0f}x', ratio >= 20)


def bench_joints(quick: bool, env: dict) -> Table:
    """Feed damper_node a 10k-joint JointState: its RSS, its forces and its SIGINT answer."""
    table = Table(f'JointState of {JOINTS} joints: the reader, and damper_node over DDS',
                  ['run', 'input', 'figure', 'node RSS [MiB] first / last', 'SIGINT answer'])
    _read_rates(table)
    from .processes import Probe  # noqa: PLC0415 - rclpy from here on
    from diagnostic_msgs.msg import DiagnosticArray  # noqa: PLC0415
    from sensor_msgs.msg import JointState  # noqa: PLC0415

    seconds = 5.0 if quick else 20.0
    node = start_process(['damper_ros.ros.entry', '--ros-args', '-p', 'input_type:=joint_state',
                          '-p', f'joint_name:=j{JOINT}'], env)
    probe = Probe()
    published = []

    def on_diag(msg):
        for s in msg.status:
            kv = {v.key: v.value for v in s.values}
            if 'publish_rate_hz' in kv:
                published.append(float(kv['publish_rate_hz']))

    probe.node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    pub = probe.node.create_publisher(JointState, 'joint_states', 10)
    try:
        probe.wait_for(lambda: pub.get_subscription_count() >= 1, 20.0)
        msg = _message()
        rss_first = _rss_mib(node.pid)
        t0 = time.monotonic()
        sent = 0
        while time.monotonic() - t0 < seconds:
            now = time.time_ns()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now, 1_000_000_000)
            msg.position[JOINT] = 0.01 * math.sin(2 * math.pi * 2.0 * (time.monotonic() - t0))
            pub.publish(msg)
            sent += 1
            wait = t0 + sent * 1e-3 - time.monotonic()  # at most 1 kHz
            probe.executor.spin_once(timeout_sec=max(wait, 0.0))
        rate = sent / (time.monotonic() - t0)
        probe.spin_for(1.5)  # the last diagnostics
        rss_last = _rss_mib(node.pid)
        t = time.monotonic()
        node.send_signal(signal.SIGINT)
        node.wait(10)
        answer = time.monotonic() - t
    finally:
        probe.close()
        if node.poll() is None:
            node.kill()
            node.wait()
    forces = sorted(published[1:-1] or published or [0.0])
    table.rows.append([
        'damper_node, input_type joint_state, timer mode 1 kHz',
        f'{rate:.0f} messages/s of {JOINTS} joints for {seconds:g} s (as fast as this '
        'Python publisher goes, at most 1 kHz)',
        f'forces published {forces[len(forces) // 2]:.0f}/s (median of its diagnostics, '
        f'min {forces[0]:.0f})',
        f'{rss_first:.0f} / {rss_last:.0f}', f'{answer:.2f} s, exit {node.returncode}'])
    table.target('node RSS grows by less than 20 MiB over the run',
                 f'{rss_last - rss_first:+.0f} MiB', rss_last - rss_first < 20)
    table.target('SIGINT answered within 1 s, exit 0', f'{answer:.2f} s, exit {node.returncode}',
                 answer < 1.0 and node.returncode == 0)
    table.notes.append("the node's forces: its own diagnostics (publish_rate_hz); the peer of "
                       "the first rows is rclpy's deserialisation of the same bytes, in this "
                       'process.')
    return table
