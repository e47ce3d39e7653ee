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
Hostile input and process faults against damper_node running as its own process (real DDS).

The node is started as a user starts it; the test process publishes the faults and
watches force, energies and /diagnostics.  Every test claims its own ROS domain.
"""

import math
import os
import re
import signal
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import pytest
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64
from test_node_process import node_command

pytestmark = pytest.mark.slow  # every test here starts processes

OVERRIDES = [
    '-p',
    'diagnostics_period:=0.2',
    '-p',
    'input_timeout:=0.2',
    '-p',
    'max_displacement:=1.0',
    '-p',
    'max_velocity:=5.0',
]


class Watcher:
    """Publishes displacement; records every output and the latest diagnostics of the node."""

    def __init__(self, context):
        self.node = Node('fault_watcher', context=context)
        self.pub = self.node.create_publisher(Float64, 'displacement', 10000)
        self.outputs = {'force': [], 'energy/upper': [], 'energy/lower': []}
        for topic, sink in self.outputs.items():
            self.node.create_subscription(Float64, topic, lambda m, s=sink: s.append(m.data), 1000)
        self.diags = []
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)

    def _on_diag(self, msg):
        for s in msg.status:
            if s.hardware_id == 'damper_ros':
                self.diags.append((s.level, s.message, {kv.key: kv.value for kv in s.values}))

    def spin(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.002)

    def drain(self, quiet=0.1, timeout=5.0):
        """Spin until no output has arrived for ``quiet`` seconds (at most ``timeout``)."""
        end = time.monotonic() + timeout
        seen, last = -1, time.monotonic()
        while time.monotonic() < end:
            n = sum(len(xs) for xs in self.outputs.values())
            if n != seen:
                seen, last = n, time.monotonic()
            elif time.monotonic() - last >= quiet:
                return
            self.executor.spin_once(timeout_sec=0.01)

    def spin_until(self, cond, timeout, what):
        """Spin until ``cond()``; ``what`` (a string, or a function of one) names it on timeout."""
        end = time.monotonic() + timeout
        while not cond():
            assert time.monotonic() < end, \
                f'timed out waiting for {what() if callable(what) else what}'
            self.executor.spin_once(timeout_sec=0.01)

    def stream(self, values, rate=1000.0):
        """Publish values paced at ``rate`` (spinning between samples)."""
        period = 1.0 / rate
        t0 = time.monotonic()
        for k, u in enumerate(values):
            self.pub.publish(Float64(data=u))
            while time.monotonic() < t0 + (k + 1) * period:
                self.executor.spin_once(timeout_sec=0.0005)

    def all_finite(self):
        return all(math.isfinite(x) for xs in self.outputs.values() for x in xs)

    def destroy(self):
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()


def start_node(*extra):
    return subprocess.Popen(
        node_command(*OVERRIDES, *extra), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def participant_id(log):
    """Return the Fast DDS participant id damper_node logs at start."""
    found = re.search(r'Fast DDS participant id (\d+) ', log)
    assert found, f"no participant id in the node's log: {log[-500:]}"
    return int(found.group(1))


def stop_node(proc):
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0 and 'Traceback' not in err, err
    return err


@pytest.fixture
def setup(context):
    procs, watchers = [], []

    def make(*extra):
        proc = start_node(*extra)
        w = Watcher(context)
        procs.append(proc)
        watchers.append(w)
        w.spin_until(
            lambda: w.pub.get_subscription_count() >= 1 and w.node.count_publishers('force') >= 1,
            20.0,
            'the node',
        )
        # discovery is complete on the node's side too once it reports our publisher
        w.spin_until(
            lambda: w.diags and int(w.diags[-1][2]['input_publishers']) >= 1,
            10.0,
            "the node's view",
        )
        return proc, w

    try:
        yield make
    finally:
        for w in watchers:
            w.destroy()
        for p in procs:
            if p.poll() is None:
                stop_node(p)


#: ``max_force`` of the burst test, N: above the model's force of its 0.2 m/s ramps (6 kN).
MAX_FORCE_N = 20_000.0


def ramp(n, start=0.0, speed=0.05, rate=1000.0):
    return [start + speed * k / rate for k in range(n)]


def test_non_finite_huge_and_jumping_samples(setup):
    proc, w = setup()
    good = ramp(300)
    bad = {
        50: math.nan,
        80: math.inf,
        110: -math.inf,
        140: 1e300,
        170: 5.0,
        200: -7.5,
        230: good[230] + 0.5,
    }  # +0.5 m in 1 ms: 500 m/s
    w.stream([bad.get(k, u) for k, u in enumerate(good)])
    w.spin_until(
        lambda: w.diags and int(w.diags[-1][2]['samples_received']) >= 300,
        5.0,
        'all samples counted',
    )
    kv = w.diags[-1][2]
    assert int(kv['rejected_nonfinite']) == 3 and int(kv['rejected_displacement']) == 3
    assert int(kv['rejected_velocity']) == 1
    assert int(kv['samples_accepted']) == 293
    # the young sample clock held its first samples for its line, then took them; this
    # writer publishes from a loop that also spins its executor, so about one run in ten
    # its phase wanders and the clock times it by its source stamps (SAMPLE_CLOCK.md)
    assert 0 < int(kv['samples_held']) and int(kv['samples_held_now']) == 0
    assert kv['input_stamp_in_use'] in ('clock', 'source'), kv['input_stamp_last_transition']
    assert any(
        level == 1 and 'rejected' in msg
        for level, msg, _ in [(ord(a), b, c) for a, b, c in w.diags]
    )
    assert w.all_finite() and len(w.outputs['force']) > 100
    assert max(abs(F) for F in w.outputs['force']) < 1e4  # a ramp at 0.05 m/s
    assert proc.poll() is None


@pytest.mark.long
def test_duplicates_bursts_and_20k_per_second(setup):
    # the rig's safety limit: beside a busy core this publisher cannot keep 20 kHz (twice the
    # rate the node is built for) and catches up in bursts, its source stamps microseconds
    # apart for samples 50 us of its ramp apart; the stamps fit no clock and time the samples
    # (SOURCE, WARN), and the model's force at the velocities they imply reached 34-56 kN
    proc, w = setup('-p', f'max_force:={MAX_FORCE_N}')
    w.stream([0.0] * 100)
    burst = ramp(1000, speed=0.2, rate=100_000.0)  # 1000 samples spanning 10 ms of a 0.2 m/s ramp
    for u in burst:  # as fast as the publisher goes
        w.pub.publish(Float64(data=u))
    # under load the burst can take many seconds to reach the node (see the settle below)
    w.spin_until(
        lambda: w.diags and int(w.diags[-1][2]['samples_received']) >= 100 + len(burst),
        60.0,
        lambda: 'the burst at the node; received, lost per diagnostics: '
        + str([(d[2]['samples_received'], d[2]['samples_lost']) for d in w.diags[-8:]]),
    )
    fast = ramp(10_000, start=burst[-1], speed=0.2, rate=20_000.0)
    w.stream(fast, rate=20_000.0)
    sent = 100 + len(burst) + len(fast)

    def counts():
        kv = w.diags[-1][2]
        return {k: int(kv[k]) for k in (
            'samples_received', 'samples_accepted', 'samples_lost', 'samples_held_now',
            'rejected_nonfinite', 'rejected_displacement', 'rejected_velocity', 'rejected_order',
            'rejected_message', 'rejected_stamp', 'samples_foreign')}

    def settled():  # the node's count no longer moves (or has everything)
        seen = [int(d[2]['samples_received']) for d in w.diags[-4:]]
        return len(seen) == 4 and (seen[-1] >= sent or len(set(seen)) == 1)

    # with a core busy the node's count can creep up for tens of seconds after the stream
    # (seen: 2656 -> 4160 received in 7 s, none lost: samples still in transit, in reliable
    # DDS's repair or the node's queue), so the deadline is long; the counts must still add up
    w.spin_until(settled, 90.0, lambda: 'the counts to settle; received, lost per diagnostics: '
                 + str([(d[2]['samples_received'], d[2]['samples_lost']) for d in w.diags[-8:]]))
    # one more sample: a sample dropped at the end of a stream shows as a gap in the sequence
    # numbers only once a later one arrives
    w.pub.publish(Float64(data=fast[-1]))
    sent += 1
    w.spin_until(lambda: counts()['samples_received'] + counts()['samples_lost'] >= sent
                 and counts()['samples_held_now'] == 0, 30.0, 'the last sample')
    c = counts()
    rejected = sum(v for k, v in c.items() if k.startswith('rejected_'))
    # every sample published is accounted for: received (accepted, rejected by reason, or
    # held), or lost (a gap in the sequence: dropped before the node took it, which 20k/s on
    # two cores can be; the input-rate table of BENCHMARKS.md)
    assert c['samples_accepted'] + rejected + c['samples_held_now'] == c['samples_received']
    assert c['samples_received'] + c['samples_lost'] == sent, c
    assert c['samples_foreign'] == 0
    kv = w.diags[-1][2]
    assert int(kv['duplicate_samples']) >= 99
    assert w.all_finite() and max(abs(F) for F in w.outputs['force']) <= MAX_FORCE_N
    # a force at the limit is a clamped one, counted (and an ERROR in the status)
    at_limit = sum(1 for F in w.outputs['force'] if abs(F) == MAX_FORCE_N)
    assert int(kv['forces_clamped']) >= at_limit


@pytest.mark.long
def test_publisher_dies_comes_back_and_two_publishers(setup):
    proc, w = setup()
    env = dict(os.environ)
    rig_cmd = [
        sys.executable,
        '-m',
        'damper_ros.ros.rig',
        '--case',
        '3',
        '--rate',
        '1000',
        '--duration',
        '30',
        '--settle',
        '0.0',
    ]
    rig = subprocess.Popen(rig_cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        w.spin_until(lambda: len(w.outputs['force']) > 300, 20.0, "the rig's stream")
        # two publishers on displacement: the watcher's own and the rig
        w.spin_until(
            lambda: w.diags and w.diags[-1][2]['input_publishers'] == '2', 5.0, '2 publishers'
        )
        assert ord(w.diags[-1][0]) >= 1 and '2 publishers' in w.diags[-1][1]
        rig.send_signal(signal.SIGKILL)  # dies mid-stream
        rig.wait(5)
        w.spin_until(lambda: w.diags and w.diags[-1][2]['state'] == 'stale', 5.0, 'stale')
        assert ord(w.diags[-1][0]) == 1
        n_before = len(w.outputs['force'])
        rig = subprocess.Popen(
            rig_cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        w.spin_until(
            lambda: w.diags and int(w.diags[-1][2]['reanchors']) >= 1, 20.0, 'the resumed stream'
        )
        n_resumed = len(w.outputs['force'])
        w.spin_until(lambda: len(w.outputs['force']) >= n_resumed + 300, 5.0, '300 more forces')
        after = w.outputs['force'][n_before:]
        # Case 3 restarts at u_m = 0 from wherever it was held: a jump of up to 0.2 m, taken as a
        # translation; as motion over one tick it would be ~100 m/s and millions of N
        assert after and max(abs(F) for F in after) < 2000.0
        assert w.all_finite() and proc.poll() is None
    finally:
        rig.kill()
        rig.wait()


def _call(w, srv_type, name, request):
    client = w.node.create_client(srv_type, name)
    assert client.wait_for_service(timeout_sec=10.0)
    future = client.call_async(request)
    w.spin_until(future.done, 10.0, name)
    return future.result()


ATTACKS = [
    ('M_u', -0.04, "'M_u' = -0.04 is out of range"),
    ('K_l', 0.0, "'K_l' = 0.0 is out of range"),
    ('mu', math.nan, 'is not finite'),
    ('K_u', math.inf, 'is not finite'),
    ('dt', 0.0, 'read-only'),
    ('publish_rate', 50.0, 'read-only'),
    ('C_d', 1.5, "'C_d' = 1.5 is out of range; allowed range (0, 1]"),
    ('rho', 'oil', 'Wrong parameter type'),
    ('n_u', 2.5, 'Wrong parameter type'),
]
# Each value in its range, but breaking a rule between parameters: pending (ros2 param load
# sets a file's parameters one at a time), the model keeping the last consistent set.
PENDING = [
    ('t_u0', 0.004),  # 2 t > 2 min(R): the log in (2.5) would be undefined
    ('R_l1', 0.0001),
    ('R_u1', 0.001),
]


def test_parameter_attacks_through_the_service(setup):
    proc, w = setup()
    w.stream(ramp(200))
    names = [a[0] for a in ATTACKS]
    before = _call(
        w, GetParameters, '/damper_node/get_parameters', GetParameters.Request(names=names)
    ).values
    for name, value, needle in ATTACKS:
        req = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        result = _call(w, SetParameters, '/damper_node/set_parameters', req).results[0]
        assert not result.successful and needle in result.reason, (name, result.reason)
    for name, value in PENDING:
        req = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        assert _call(w, SetParameters, '/damper_node/set_parameters', req).results[0].successful
        n_diag = len(w.diags)
        w.spin_until(lambda: len(w.diags) > n_diag, 10.0, 'the diagnostics after ' + name)
        level, message = w.diags[-1][0], w.diags[-1][1]
        assert level == DiagnosticStatus.WARN and f'{name} = {value!r}' in message, message
        assert 'pending: ' in message and 'keeps the last consistent set' in message, message
    after = _call(
        w, GetParameters, '/damper_node/get_parameters', GetParameters.Request(names=names)
    ).values
    assert [
        Parameter.from_parameter_msg(type('P', (), {'name': n, 'value': v})()).value
        for n, v in zip(names, before)
    ] == [
        Parameter.from_parameter_msg(type('P', (), {'name': n, 'value': v})()).value
        for n, v in zip(names, after)
    ]
    # the node still takes and steps a new stream (a wait, not a count in a fixed time: a
    # loaded machine stalls)
    accepted0 = int(w.diags[-1][2]['samples_accepted'])
    n0 = len(w.outputs['force'])
    w.stream(ramp(200, start=0.01))
    w.spin_until(
        lambda: int(w.diags[-1][2]['samples_accepted']) >= accepted0 + 190, 10.0, 'the new samples'
    )
    w.spin_until(lambda: len(w.outputs['force']) > n0 + 100, 10.0, 'outputs of the new stream')
    assert w.all_finite() and proc.poll() is None


def test_kill9_restart_streams_fresh(setup, tmp_path):
    proc, w = setup()
    w.stream(ramp(300))
    proc.send_signal(signal.SIGKILL)
    proc.wait(5)
    killed_id = participant_id(proc.stderr.read())
    w.drain()  # take what the killed process had already delivered
    # start again at once, as a user would
    proc2 = start_node()
    try:
        n0 = len(w.outputs['force'])
        t0 = time.monotonic()
        w.spin_until(
            lambda: w.pub.get_subscription_count() >= 1 and w.node.count_publishers('force') >= 1,
            20.0,
            'the restarted node',
        )
        n_diag = len(w.diags)
        w.spin_until(
            lambda: len(w.diags) > n_diag and int(w.diags[-1][2]['input_publishers']) >= 1,
            10.0,
            "the restarted node's view",
        )
        assert w.diags[-1][2]['state'] == 'waiting'  # a fresh process: no state carried over
        k = 0
        while len(w.outputs['force']) == n0:
            assert time.monotonic() - t0 < 20.0, 'the restarted node does not stream'
            w.pub.publish(Float64(data=0.02 + 1e-6 * k))
            k += 1
            w.spin(0.001)
        # the new process starts at rest at its first sample: its first force is that of the
        # slow probe ramp (1 mm/s, some 30 N), not the 0.05 m/s stream's of the killed one (437 N)
        assert abs(w.outputs['force'][n0]) < 100.0
        assert all(math.isfinite(x) for x in w.outputs['force'][n0:])
    finally:
        err = stop_node(proc2)
    # the restart did not take the killed process's ports (damper_ros.participant): its peers still
    # hold the killed one's locators, and a reader on them is reached only seconds later
    assert participant_id(err) != killed_id


def test_a_reset_flood_with_nobody_reading_the_log_does_not_freeze_the_node(setup):
    """
    300 resets with the stderr of the node on a pipe nobody reads (64 KiB: ~220 lines).

    The rod moves, so each is refused (a reset would step the force: a jolt a rig follows,
    from any DDS peer), logged (rate-limited) and answered; the model goes on unharmed.
    """
    from std_srvs.srv import Trigger  # noqa: PLC0415

    proc, w = setup()
    w.stream(ramp(100))
    client = w.node.create_client(Trigger, '/damper_node/reset')
    assert client.wait_for_service(timeout_sec=10.0)
    for _ in range(300):
        future = client.call_async(Trigger.Request())
        w.spin_until(future.done, 10.0, 'a reset reply')  # a frozen node answers none
        reply = future.result()
        assert not reply.success and reply.message.startswith('reset refused')
    n0 = len(w.outputs['force'])
    w.stream(ramp(200, start=0.005))
    w.spin_until(lambda: len(w.outputs['force']) > n0 + 100, 10.0, 'forces after the flood')
    w.spin_until(lambda: w.diags and int(w.diags[-1][2]['log_lines_suppressed']) >= 290, 10.0,
                 'the suppressed lines counted')
    assert proc.poll() is None


@pytest.mark.long
def test_a_huge_parameter_file_is_refused_at_once(setup, tmp_path):
    """100k keys would keep rcl parsing for many seconds, deaf to signals: refused first."""
    big = tmp_path / 'big.yaml'
    with open(big, 'w', encoding='utf-8') as fh:
        fh.write('/**:\n  ros__parameters:\n')
        fh.writelines(f'    p{k}: 1.0\n' for k in range(100_000))
    proc = start_node('--params-file', str(big))
    _, err = proc.communicate(timeout=120)
    lines = [x for x in err.strip().splitlines() if x.strip()]
    # the one line is the node's own count, before rclpy.init: rcl never parsed the file (it
    # would have logged its participant, or been killed at the timeout)
    assert proc.returncode == 1 and len(lines) == 1 and '100000 parameters' in lines[0], err
    assert 'participant' not in err
