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
import signal
import subprocess
import sys
import time

from damper_ros.core.cases import CASES
from damper_ros.ros.entry import HANDLERS_LINE
from processes import stderr_until, tool_command
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Float64

pytestmark = pytest.mark.slow  # every test here starts processes

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, 'config', 'damper.yaml')


def node_command(*ros_args):
    """Return ``damper_node --ros-args ROS_ARGS`` of the package under test."""
    return tool_command('damper_node') + ['--ros-args', *ros_args]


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
        assert all(abs(F) < 1e4 for F in peer.force)
        # E of (3.5) is zero only at rest: while the rod moves the pressure deflects the
        # upper sub-piston (offline, this ramp: 1.3e-5 J), and a stale or zeroed energy
        # stream fails here
        assert len(peer.e_u) >= 20 and min(peer.e_u[-20:]) > 0.0, peer.e_u[-20:]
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
        err_lines = stderr_until(proc, 'no section for')
        assert any(
            'has no section for /damper_node' in x and str(other) in x for x in err_lines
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


@pytest.mark.parametrize('name,text,needle', [
    ('list.yaml', '- 1\n- 2\n', 'found a list'),
    ('garbage.yaml', None, 'not text'),
    ('rpl.yaml', 'damper_node:\n  ros__parameters: [1, 2]\n', 'is a list, not a mapping'),
    ('extra.yaml', 'damper_node:\n  ros__parameters:\n    rho: 1.0\n  extra: 1\n',
     "'extra' beside 'ros__parameters'"),
    ('adir', 'dir', 'a directory, not a file'),
    ('missing.yaml', 'missing', 'not found'),
    ('simtime.yaml', 'damper_node:\n  ros__parameters:\n    use_sim_time: 1\n',
     "'use_sim_time' = 1"),
    ('yaml.yaml', 'damper_node: [unclosed\n', 'not valid YAML at line'),
])
def test_parameter_files_rcl_cannot_read_exit_1_with_one_line(
    domain_id, tmp_path, name, text, needle
):
    path = tmp_path / name
    if text == 'dir':
        path.mkdir()
    elif text is None:
        path.write_bytes(bytes(range(256)) * 4)
    elif text != 'missing':
        path.write_text(text)
    proc = start('--params-file', str(path))
    _, err = proc.communicate(timeout=30)
    lines = [x for x in err.strip().splitlines() if x.strip()]
    assert proc.returncode == 1 and len(lines) == 1, err
    assert lines[0].startswith('damper_node: error: invalid parameters: parameter file')
    assert str(path) in lines[0] and needle in lines[0], lines[0]


def test_unknown_and_duplicate_keys_and_a_namespaced_node_are_warned_about(domain_id,
                                                                           tmp_path):
    f = tmp_path / 'typo.yaml'
    f.write_text('damper_node:\n  ros__parameters:\n    rhoo: 835.0\n    M_u: 0.04\n'
                 '    M_u: 0.05\n')
    proc = start('--params-file', str(f))
    try:
        lines = stderr_until(proc, "unknown parameter 'rhoo'")
        text = ''.join(lines)
        assert "unknown parameter 'rhoo'" in text and "did you mean 'rho'?" in text, text
        assert "'M_u' is given twice" in text, text
    finally:
        assert stop(proc, signal.SIGINT)[0] == 0
    # namespaced: ROS matches the key 'damper_node' only to /damper_node
    proc = start('--params-file', str(CONFIG), '-r', '__ns:=/rig/front_left')
    try:
        lines = stderr_until(proc, 'has no section for /rig/front_left/damper_node')
        assert any('has no section for /rig/front_left/damper_node' in x for x in lines), lines
    finally:
        assert stop(proc, signal.SIGINT)[0] == 0


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize('after', [0.0, 0.05, 0.2, 0.5])
def test_a_signal_early_in_start_up_exits_0_without_a_traceback(domain_id, sig, after):
    """
    A signal at any moment after the handlers are in (imports, rclpy.init, the node) is honoured.

    The moment is counted from the node's own line that says so: the interpreter's start-up
    before it is not the node's to guard, and a loaded machine stretches it at random.
    """
    env = dict(os.environ, DAMPER_ROS_ANNOUNCE_HANDLERS='1')
    proc = subprocess.Popen(node_command(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env)
    first = proc.stderr.readline()  # blocks until the node writes it (or exits)
    assert first.strip() == HANDLERS_LINE, first
    time.sleep(after)  # the point: a signal at a given moment of the start-up
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0 and 'Traceback' not in err, (proc.returncode, err)


def _udp_sockets(pid):
    """Return (address, port) of every UDP socket the process holds."""
    inodes = set()
    for fd in os.listdir(f'/proc/{pid}/fd'):
        try:
            target = os.readlink(f'/proc/{pid}/fd/{fd}')
        except OSError:
            continue
        if target.startswith('socket:['):
            inodes.add(target[8:-1])
    out = []
    for line in open('/proc/net/udp', encoding='ascii').read().splitlines()[1:]:
        f = line.split()
        if f[9] in inodes:
            ip, port = f[1].split(':')
            addr = '.'.join(str(int(ip[i:i + 2], 16)) for i in (6, 4, 2, 0))
            out.append((addr, int(port, 16)))
    return out


# DDSI-RTPS 2.5, 9.6.1.1: the well-known ports PB + DG * domain + offset (+ PG * participant)
RTPS_PB, RTPS_DG, RTPS_PG = 7400, 250, 2
RTPS_D0, RTPS_D1, RTPS_D2, RTPS_D3 = 0, 10, 1, 11  # d0, d1: builtin; d2, d3: user


def _rtps_receive_sockets(sockets, domain_id):
    """
    Return the sockets on the well-known RTPS receive ports of ``domain_id``.

    Fast DDS also opens sending sockets on each interface, bound to port 0: the kernel gives
    them an ephemeral port, which may fall inside the domain's range of 250 ports (on
    32768-60999 for a domain id from 101 up).  A unicast receive port comes as a pair
    (d1, d3 of one participant); a lone port at a pair's place is such a sending socket.
    """
    base = RTPS_PB + RTPS_DG * domain_id
    ports = {p for _, p in sockets}
    out = []
    for a, p in sockets:
        off = p - base
        if off in (RTPS_D0, RTPS_D2):
            out.append((a, p))
        elif RTPS_D1 <= off < RTPS_DG:
            k, r = divmod(off - RTPS_D1, RTPS_PG)
            other = base + RTPS_D1 + RTPS_PG * k + (RTPS_D3 - RTPS_D1 if r == 0 else 0)
            if r in (0, 1) and other in ports:
                out.append((a, p))
    return out


@pytest.mark.parametrize('profile', [False, True])
def test_the_loopback_profile_keeps_the_rtps_ports_on_loopback(context, domain_id, profile):
    """config/fastdds_loopback.xml: every RTPS port of the node on 127.0.0.1 (else 0.0.0.0)."""
    env = dict(os.environ)
    if profile:
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = os.path.join(
            ROOT, 'config', 'fastdds_loopback.xml'
        )
    proc = subprocess.Popen(node_command(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env)
    try:
        n = Node('probe', context=context)
        ex = SingleThreadedExecutor(context=context)
        ex.add_node(n)
        deadline = time.monotonic() + 20.0
        while n.count_publishers('force') < 1 and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        assert n.count_publishers('force') >= 1  # it talks to us over loopback
        rtps = _rtps_receive_sockets(_udp_sockets(proc.pid), domain_id)
        assert rtps
        if profile:
            assert all(a == '127.0.0.1' for a, _ in rtps), rtps
        else:
            assert any(a == '0.0.0.0' for a, _ in rtps), rtps
        ex.shutdown(timeout_sec=1.0)
        n.destroy_node()
    finally:
        assert stop(proc, signal.SIGINT)[0] == 0


def test_the_rig_stops_on_sigint_without_a_rosout_error(domain_id):
    proc = subprocess.Popen([sys.executable, '-m', 'damper_ros.ros.rig', '--duration', '30',
                             '--wait-for', '', '--wait-timeout', '0.5', '--settle', '0'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines = stderr_until(proc, 'publishing Case')
    assert any('publishing Case' in x for x in lines), lines
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=20)
    assert proc.returncode == 0 and 'Traceback' not in err, err
    assert 'Failed to publish log message' not in err and 'stopped:' in err, err


def test_the_rig_warms_its_publish_path_on_its_hidden_topic_only(context):
    """
    At 100 Hz every instant follows an idle stretch: one warm-up message before each sample.

    The warm-ups go to ``/damper_rig/_warmup`` (hidden: a name token starts with ``_``);
    ``displacement`` carries the samples and nothing else, one message per sample in order.
    """
    probe = Node('probe', context=context)
    samples, warm = [], []
    probe.create_subscription(Float64, 'displacement', lambda m: samples.append(m.data), 1000)
    probe.create_subscription(Float64, '/damper_rig/_warmup', lambda m: warm.append(m.data),
                              1000)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(probe)
    proc = subprocess.Popen(
        [sys.executable, '-m', 'damper_ros.ros.rig', '--rate', '100', '--duration', '0.5',
         '--wait-for', 'probe', '--settle', '1.0'],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60.0
        while proc.poll() is None and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.01)
        for _ in range(100):  # what is still on the way
            ex.spin_once(timeout_sec=0.01)
        _, err = proc.communicate(timeout=20)
        assert proc.returncode == 0, err
        assert 'done: 51 samples published' in err, err
        assert samples == pytest.approx([CASES[2].u_m(k / 100.0) for k in range(51)])
        assert 0 < len(warm) <= 51  # one before each sample, once discovery matched it
    finally:
        if proc.poll() is None:
            proc.kill()
        ex.shutdown(timeout_sec=1.0)
        probe.destroy_node()


def test_the_rig_runs_real_time_or_says_in_one_line_why_not():
    """``--priority``: SCHED_FIFO for the rig and the DDS threads it starts, or one line."""
    code = ('import os; from damper_ros.ros.rig import real_time; r = real_time(10); '
            'print(r or os.sched_getscheduler(0) == os.SCHED_FIFO)')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True, timeout=60).stdout.strip()
    assert out == 'True' or ('going on at normal priority' in out and '\n' not in out), out
    bad = subprocess.run([sys.executable, '-m', 'damper_ros.ros.rig', '--priority', '100'],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and 'expected a priority 0-99' in bad.stderr, bad.stderr
    assert 'Traceback' not in bad.stderr


def _lifecycle(peer, transition):
    """Call /damper_node/change_state over DDS (as ``ros2 lifecycle set`` does); its success."""
    from lifecycle_msgs.msg import Transition  # noqa: PLC0415
    from lifecycle_msgs.srv import ChangeState  # noqa: PLC0415

    client = peer.node.create_client(ChangeState, '/damper_node/change_state')
    peer.spin_until(client.service_is_ready, 20.0, 'the lifecycle service')
    future = client.call_async(ChangeState.Request(transition=Transition(label=transition)))
    peer.spin_until(future.done, 10.0, f'the {transition} transition')
    peer.node.destroy_client(client)
    return future.result().success


def test_the_managed_node_of_the_readme_configures_activates_and_streams(context, tmp_path):
    """``damper_managed_node`` as the README prints it, brought up over DDS, then SIGINT."""
    from test_cli import readme_commands  # noqa: PLC0415

    words = next(w for w in readme_commands() if w[0] == 'damper_managed_node')
    os.makedirs(tmp_path / 'config')
    with open(CONFIG) as src, open(tmp_path / 'config' / 'damper.yaml', 'w') as dst:
        dst.write(src.read())
    proc = subprocess.Popen(tool_command(words[0]) + words[1:], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    peer = Peer(context)
    try:
        # unconfigured: no force publisher, no input
        assert _lifecycle(peer, 'configure')
        peer.spin_until(lambda: peer.node.count_publishers('force') >= 1, 10.0, 'force pub')
        assert peer.pub.get_subscription_count() == 0  # inactive: no input yet
        assert _lifecycle(peer, 'activate')
        peer.spin_until(lambda: peer.pub.get_subscription_count() >= 1, 10.0, 'the input')
        t0 = time.monotonic()
        while len(peer.force) < 100:
            assert time.monotonic() - t0 < 20.0, 'no force stream'
            peer.pub.publish(Float64(data=0.002 * (time.monotonic() - t0)))
            peer.executor.spin_once(timeout_sec=0.002)
        assert peer.force[-1] > 0.0 and all(abs(F) < 1e4 for F in peer.force)
        assert _lifecycle(peer, 'deactivate')
        peer.spin_until(lambda: peer.pub.get_subscription_count() == 0, 10.0, 'input gone')
    finally:
        peer.destroy()
        code, took, out, err = stop(proc, signal.SIGINT)
    assert code == 0 and 'Traceback' not in err, err
    for step in ('configure', 'activate', 'deactivate'):
        assert f'lifecycle: {step}' in err, err[-2000:]
