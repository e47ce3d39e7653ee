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
A whole vehicle on one node: four dampers behind one JointState, over real DDS.

A separate ``damper_rig`` process publishes one 4-joint sensor_msgs/JointState at 1 kHz
(four different signals: Cases 1, 2, 3 and a scaled Case 2); the node (``joint_names``, two
parameter sets given as ``<joint>.<name>``) runs in this process on its executor.  Every
force of every joint, read from ``<joint>/wrench`` (stamped with its model time), must be
the offline replay of that joint's recorded samples with that joint's parameters at that
time (the replay ``damper_sim`` runs, :func:`run_samples`): within 2 % of the joint's
offline max|F|, quiet, with one core busy, and through a stall of the node's executor.
"""

import os
import subprocess
import sys
import time

from damper_ros.core.params import ModelParams
from damper_ros.core.rigrecord import read_rig_record
from damper_ros.core.simulate import force_error, run_samples
from damper_ros.ros.node import DamperNode
from damper_ros.ros.parameters import ParameterStartupError
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

JOINTS = ['fl', 'fr', 'rl', 'rr']
CASES = '1,2,3,2'
SCALES = '1,1,1,0.6'
#: fr and rr run a stiffer sub-piston spring and a narrower upper piston (the second set)
STIFF = {'K_u': 40000.0, 'K_l': 40000.0, 'r_u': 8.0e-5}
SECOND = ('fr', 'rr')
DURATION_S = 2.6
#: The node's own stall in the 'stalled' run, s: its executor stops (a garbage collection, a
#: descheduled process) while the rig goes on; beyond input_timeout + max_substeps dt.
STALL_S = 0.3


def _params(joint):
    return ModelParams(**STIFF) if joint in SECOND else ModelParams()


def _read_record(path):
    rec = read_rig_record(path)
    return rec.t_ns, {j: rec.u[j] for j in JOINTS}


class _Listener:
    """Every joint's wrench (model time, -F_d), the effort commands, the diagnostics."""

    def __init__(self, context):
        self.node = Node('vehicle_listener', context=context)
        self.wrench = {j: [] for j in JOINTS}
        for j in JOINTS:
            self.node.create_subscription(
                WrenchStamped, f'{j}/wrench',
                lambda m, j=j: self.wrench[j].append(
                    (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec,
                     -m.wrench.force.z)), 10000)
        self.efforts = []
        self.node.create_subscription(Float64MultiArray, 'efforts',
                                      lambda m: self.efforts.append(list(m.data)), 10000)
        self.diag = []
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self.diag.append, 100)


def _spin_until(executor, cond, timeout, what):
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, f'timed out after {timeout} s waiting for {what}'
        executor.spin_once(timeout_sec=0.01)


@pytest.mark.slow  # starts processes
@pytest.mark.long  # about 30 s a run: scripts/test.sh runs it (colcon test with --long)
@pytest.mark.parametrize('load', ['quiet', 'one core busy', 'stalled'])
def test_four_joints_over_dds_equal_the_offline_replay_of_each_joint(context, tmp_path, load):
    """
    Every force of every joint is the offline replay's, quiet, beside a busy core, or stalled.

    ``stalled``: once the node has taken a second of samples its executor stops for
    ``STALL_S`` while the rig goes on; the samples queued meanwhile hold the whole backlog,
    which the node steps through (nothing dropped), so the forces stay the model's.
    """
    overrides = [Parameter('joint_names', value=JOINTS),
                 Parameter('input_type', value='joint_state'),
                 Parameter('wrench_topic', value='wrench'),
                 Parameter('effort_topic', value='efforts'),
                 Parameter('executor', value='single_threaded')]
    overrides += [Parameter(f'{j}.{k}', value=v) for j in SECOND for k, v in STIFF.items()]
    node = DamperNode(context=context, parameter_overrides=overrides)
    listener = _Listener(context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(listener.node)
    # every joint's wrench and the efforts matched before the rig starts: each joint's
    # forces from the first one on
    pubs = [j.wrench.pub for j in node.outputs.joints] + [node.outputs.effort]
    _spin_until(executor, lambda: all(p.get_subscription_count() >= 1 for p in pubs), 10.0,
                'discovery of the listener')
    record = str(tmp_path / 'rig.csv')
    hog = (subprocess.Popen([sys.executable, '-c', 'while True: pass'])
           if load == 'one core busy' else None)
    rig = subprocess.Popen(
        [sys.executable, '-m', 'damper_ros.ros.rig', '--type', 'joint_state', '--joint',
         ','.join(JOINTS), '--case', CASES, '--scale', SCALES, '--duration', str(DURATION_S),
         '--wait-for', 'damper_node', '--settle', '0.5', '--record', record],
        env=dict(os.environ), stderr=subprocess.PIPE, text=True)
    c = node.stepper.counters
    try:
        if load == 'stalled':
            _spin_until(executor, lambda: c.accepted >= 1000, 60.0, 'a second of samples')
            time.sleep(STALL_S)  # the node's executor stops; the rig goes on
        _spin_until(executor, lambda: rig.poll() is not None, 60.0, 'the rig to finish')
        t_ns, u = _read_record(record)
        _spin_until(executor, lambda: c.received + c.samples_lost >= len(t_ns), 60.0,
                    'the node to take every sample')
        node.stop()  # no tick after the last sample: every force sent can be counted in
        last = [0, time.monotonic()]

        def settled():  # every force in flight, or none for 2 s
            n = sum(len(w) for w in listener.wrench.values())
            if n != last[0]:
                last[0], last[1] = n, time.monotonic()
            return n >= len(JOINTS) * c.published or time.monotonic() - last[1] > 2.0

        _spin_until(executor, settled, 30.0, 'the forces in flight')
        _spin_until(executor, lambda: any(len(d.status) == 1 + len(JOINTS)
                                          for d in listener.diag), 10.0, 'the diagnostics')
    finally:
        for proc in (rig, hog):
            if proc is not None and proc.poll() is None:
                proc.kill()
        err = rig.communicate()[1]
        if hog is not None:
            hog.wait()
        executor.shutdown()
        node.destroy_node()
        listener.node.destroy_node()
    assert rig.returncode == 0, err
    assert c.rejected == 0 and c.samples_lost == 0 and len(t_ns) > 2500
    assert c.dropped_steps == 0, c  # a stall of the node is stepped through
    if load == 'stalled':
        assert c.overruns >= 1, c  # the stall happened: a backlog beyond one tick's cap
    # one sample time for all joints: each joint's forces at the same model times
    times = {j: [t for t, _ in listener.wrench[j]] for j in JOINTS}
    assert all(times[j] == times['fl'] for j in JOINTS)
    # most forces sent arrive (the outputs keep 10, a listener that falls behind loses the
    # oldest); how many ticks the node ran beside the rig and a busy core is the HIL
    # benchmark's figure, not this test's
    received = len(times['fl'])
    assert 0 < c.published and received >= c.published / 2, (received, c.published)
    dt = ModelParams().dt
    worst = {}
    for j in JOINTS:
        ref = run_samples(_params(j), (t_ns - t_ns[0]) * 1e-9, u[j])
        scale = np.max(np.abs(ref['F_d']))
        t = (np.array(times[j]) - t_ns[0]) * 1e-9
        F = np.array([f for _, f in listener.wrench[j]])
        assert np.all(np.isfinite(F)) and np.max(np.abs(F)) <= 1.05 * scale
        # within the samples' span; after the last one the node holds u_m (stale input)
        within = t <= ref['t'][-1]
        assert within.sum() >= len(t_ns) / 4  # a quarter of the samples' ticks, at least
        worst[j] = np.max(force_error(ref['t'], ref['F_d'], t[within], F[within], dt)) / scale
    print(f'[{load}] worst error per joint (share of its offline max|F|): {worst}')
    assert max(worst.values()) <= 0.02, worst
    # the joints are four different dampers: their forces differ
    peaks = [np.max(np.abs([f for _, f in listener.wrench[j]])) for j in JOINTS]
    assert len({round(p) for p in peaks}) == len(JOINTS), peaks
    # the effort command: N entries in joint_names order, -F_d each
    assert listener.efforts and all(len(e) == len(JOINTS) for e in listener.efforts)
    # diagnostics: the node's status and one per damper, named after the node and joint
    names = [s.name for s in listener.diag[-1].status]
    assert names[1:] == [f'{names[0]}/{j}' for j in JOINTS], names


def _vehicle(context, **extra):
    overrides = {'joint_names': JOINTS, 'input_type': 'joint_state',
                 'executor': 'single_threaded', **extra}
    return DamperNode(context=context, parameter_overrides=[
        Parameter(k, value=v) for k, v in overrides.items()])


@pytest.mark.parametrize('extra, needle', [
    ({'fr.K_u': -1.0}, "parameter 'fr.K_u' = -1.0 is out of range; allowed range (0, inf)"),
    ({'rl.R_u1': 0.001}, "joint 'rl': parameter 'rl.R_u1' = 0.001 is out of range"),
    ({'fl.K_u': 30000}, "parameter 'fl.K_u': Trying to set parameter 'fl.K_u' to '30000' of "
                        "type 'INTEGER', expecting type 'DOUBLE'"),
    ({'input_type': 'float64'}, "'joint_names' = ['fl', 'fr', 'rl', 'rr'] is not allowed"),
    ({'joint_names': ['fl', 'front-right']}, "('front-right' is not a name)"),
    ({'joint_names': ['fl', 'fl']}, "('fl' appears twice)"),
    ({'joint_name': 'fl'}, "'joint_name' = 'fl' is not allowed with joint_names set"),
])
def test_a_vehicle_parameter_refused_at_start_names_the_joint(context, extra, needle):
    with pytest.raises(ParameterStartupError) as err:
        _vehicle(context, **extra)
    assert needle in str(err.value), str(err.value)
    assert '\n' not in str(err.value)


def test_vehicle_parameters_services_and_diagnostics_per_joint(context):
    node = _vehicle(context, **{'fr.K_u': 40000.0, 'fr.r_u': 8.0e-5})
    driver = Node('vehicle_driver', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(driver)
    try:
        st = node.stepper
        assert [p.K_u for p in st.params] == [25240.0, 40000.0, 25240.0, 25240.0]
        names = node.parameters.names()
        assert {'fl.K_u', 'rr.C_d', 'rl.u_l0'} <= set(names) and 'fl.dt' not in names
        # a joint's own value: checked by its spec and with its joint's others, then applied
        result = node.set_parameters([Parameter('rl.C_d', value=0.5)])[0]
        assert result.successful, result.reason
        assert [p.C_d for p in node.parameters.joint_params] == [0.7, 0.7, 0.5, 0.7]
        st._apply_pending()
        assert st.params[2].C_d == 0.5 and st.damper.params[2].C_d == 0.5
        result = node.set_parameters([Parameter('rl.C_d', value=-0.5)])[0]
        assert not result.successful and "'rl.C_d' = -0.5 is out of range" in result.reason
        result = node.set_parameters([Parameter('rl.R_u1', value=0.001)])[0]
        assert not result.successful and "joint 'rl'" in result.reason
        result = node.set_parameters([Parameter('K_u', value=30000.0)])[0]
        assert not result.successful and "set 'fl.K_u'" in result.reason
        assert node.get_parameter('rl.C_d').value == 0.5
        # the services: ~/reset and one per joint
        services = {n for n, _ in node.get_service_names_and_types_by_node(
            node.get_name(), node.get_namespace())}
        assert {'/damper_node/reset'} | {f'/damper_node/{j}/reset' for j in JOINTS} <= services
        client = driver.create_client(Trigger, '/damper_node/rr/reset')
        _spin_until(executor, client.service_is_ready, 10.0, 'the reset service')
        future = client.call_async(Trigger.Request())
        _spin_until(executor, future.done, 10.0, 'the reset reply')
        assert future.result().success and 'nothing to reset' in future.result().message
        # a message without rr: rejected, and counted in rr's own status
        pub = driver.create_publisher(JointState, 'joint_states', 10)
        diag = []
        driver.create_subscription(DiagnosticArray, '/diagnostics', diag.append, 10)
        _spin_until(executor, lambda: pub.get_subscription_count() >= 1, 10.0, 'discovery')
        now = node.get_clock().now().to_msg()
        msg = JointState(name=JOINTS[:3], position=[0.0] * 3)
        msg.header.stamp = now
        pub.publish(msg)
        _spin_until(executor, lambda: st.joint_counts[0, 3] >= 1, 10.0, 'the rejection')
        diag.clear()
        _spin_until(executor, lambda: any(len(d.status) == 5 for d in diag), 10.0,
                    'per-joint diagnostics')
        statuses = {s.name: s for s in next(d for d in diag if len(d.status) == 5).status}
        rr = statuses['/damper_node/rr']
        values = {kv.key: kv.value for kv in rr.values}
        assert values['rejected_missing'] == str(int(st.joint_counts[0, 3]))
        assert values['joint'] == 'rr' and 'energy_residual_upper_J' in values
    finally:
        executor.shutdown()
        node.destroy_node()
        driver.destroy_node()


def test_the_vehicle_parameter_file_loads_with_no_warning(context):
    """config/vehicle.yaml: four joints, the rear axle's own springs, as rcl reads the file."""
    from damper_ros.core.paramfile import read_parameter_file, section_warnings  # noqa: PLC0415
    from damper_ros.ros.parameters import check_parameter_files  # noqa: PLC0415

    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                        'config', 'vehicle.yaml')
    check_parameter_files(['--params-file', path])
    node = DamperNode(context=context, cli_args=['--ros-args', '--params-file', path])
    try:
        joints = node.parameters.joints
        assert joints == ('front_left', 'front_right', 'rear_left', 'rear_right')
        assert [p.K_u for p in node.stepper.params] == [25240.0, 25240.0, 40000.0, 40000.0]
        assert node.outputs.effort.topic_name == '/effort_controller/commands'
        assert section_warnings([read_parameter_file(path)], node.get_fully_qualified_name(),
                                joints) == []
    finally:
        node.destroy_node()
