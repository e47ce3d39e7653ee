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


"""damper_node as a user starts it: a separate process, talking to the test over real DDS."""

import os
import shutil
import signal
import subprocess
import sys
import time

import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Float64

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, 'config', 'damper.yaml')


def node_command(*ros_args):
    """Return the console script next to this Python (the venv path), else ``python -m``."""
    script = os.path.join(os.path.dirname(sys.executable), 'damper_node')
    exe = (
        [script]
        if os.path.exists(script)
        else (
            [shutil.which('damper_node')]
            if shutil.which('damper_node')
            else [sys.executable, '-m', 'damper_ros.ros.node']
        )
    )
    return exe + ['--ros-args', *ros_args]


def start(*ros_args):
    return subprocess.Popen(
        node_command(*ros_args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def stop(proc, sig, timeout=5.0):
    t0 = time.monotonic()
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, time.monotonic() - t0, out, err


class Peer:
    """The test's side of the DDS link: publishes displacement, receives force and energies."""

    def __init__(self, context):
        self.node = Node('test_peer', context=context)
        self.pub = self.node.create_publisher(Float64, 'displacement', 10)
        self.force, self.e_u = [], []
        self.node.create_subscription(Float64, 'force', lambda m: self.force.append(m.data), 100)
        self.node.create_subscription(
            Float64, 'energy/upper', lambda m: self.e_u.append(m.data), 100
        )
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)

    def spin_until(self, cond, timeout, what):
        deadline = time.monotonic() + timeout
        while not cond():
            assert time.monotonic() < deadline, f'timed out waiting for {what}'
            self.executor.spin_once(timeout_sec=0.01)

    def destroy(self):
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()


@pytest.mark.parametrize('executor', ['single_threaded', 'events'])
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_node_process_streams_over_dds_and_exits_cleanly(context, executor, sig):
    proc = start('--params-file', CONFIG, '-p', f'executor:={executor}')
    peer = Peer(context)
    try:
        peer.spin_until(
            lambda: peer.pub.get_subscription_count() >= 1, 20.0, "the node's subscription"
        )
        peer.spin_until(
            lambda: peer.node.count_publishers('force') >= 1, 5.0, "the node's force publisher"
        )
        # a slow ramp: 2 mm/s, well inside every input limit
        t0 = time.monotonic()
        sent = 0
        while len(peer.force) < 200:
            assert time.monotonic() - t0 < 20.0, 'no force stream'
            peer.pub.publish(Float64(data=0.002 * (time.monotonic() - t0)))
            sent += 1
            peer.executor.spin_once(timeout_sec=0.002)
        assert all(abs(F) < 1e4 for F in peer.force) and peer.e_u[-1] >= 0.0
        assert peer.force[-1] > 0.0  # extending: a positive resistance
        assert proc.poll() is None
    finally:
        peer.destroy()
        code, took, out, err = stop(proc, sig)
    assert code == 0, err
    assert 'Traceback' not in err and 'Traceback' not in out
    assert took < 2.0


@pytest.mark.parametrize(
    'line,needle',
    [
        ('K_u: 25240', "'K_u' to '25240' of type 'INTEGER', expecting type 'DOUBLE'"),
        ('M_u: -0.04', "'M_u' = -0.04 is out of range; allowed range (0, inf) kg"),
        ('dt: 0.5', 'dt out of range'),
        ('R_l1: 0.003', "'R_l1' = 0.003 is out of range; allowed range (0, R_l0)"),
        ('input_qos: fast', "'input_qos' = 'fast' is not allowed"),
    ],
)
def test_bad_parameter_file_exits_non_zero_with_one_line(domain_id, tmp_path, line, needle):
    bad = tmp_path / 'bad.yaml'
    bad.write_text(f'damper_node:\n  ros__parameters:\n    {line}\n')
    proc = start('--params-file', str(bad))
    out, err = proc.communicate(timeout=30)
    assert proc.returncode != 0
    lines = [x for x in err.strip().splitlines() if x.strip()]
    assert len(lines) == 1, err
    assert needle in lines[0] and 'Traceback' not in err
    assert lines[0].startswith('damper_node: error: invalid parameters:')


def test_wildcard_parameter_file_is_read(domain_id, tmp_path):
    wild = tmp_path / 'wild.yaml'
    wild.write_text('/**:\n  ros__parameters:\n    M_u: -1.0\n')
    proc = start('--params-file', str(wild))
    _, err = proc.communicate(timeout=30)
    assert proc.returncode != 0 and "'M_u' = -1.0" in err  # the wildcard section was read


def test_parameter_file_for_another_node_is_warned_about(domain_id, tmp_path):
    """ROS ignores a section keyed by another node name silently; damper_node says so."""
    other = tmp_path / 'other.yaml'
    other.write_text('damper:\n  ros__parameters:\n    M_u: 0.05\n')
    proc = start('--params-file', str(other))
    try:
        deadline = time.monotonic() + 20.0
        err_lines = []
        while time.monotonic() < deadline:
            line = proc.stderr.readline()
            if not line:
                break
            err_lines.append(line)
            if 'no section for node' in line:
                break
        assert any(
            "no section for node 'damper_node'" in x and str(other) in x for x in err_lines
        ), err_lines
    finally:
        code, _, _, err = stop(proc, signal.SIGINT)
    assert code == 0


def test_help_prints_the_usage_and_exits_0_without_starting_the_node():
    exe = node_command()[:-1]  # without '--ros-args'
    r = subprocess.run([*exe, '--help'], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stderr
    for text in ('usage: damper_node', '--params-file', 'max_force', 'docs/PARAMETERS.md'):
        assert text in r.stdout, text
    assert 'damper model ready' not in r.stderr  # no node was started
