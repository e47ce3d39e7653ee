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


"""damper_node in-process with real rclpy: the central sim-time test and the node's behaviour."""


import os
import sys
import threading
import time

from damper_ros.core.cases import CASES
from damper_ros.core.params import ModelParams
from damper_ros.core.simulate import run_samples
from damper_ros.ros.slack import set_timer_slack, timer_slack_ns
from diagnostic_msgs.msg import DiagnosticStatus
from harness import Harness, T0_NS
import numpy as np
import pytest
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR


def _harness_factory(context, executor):
    made = []

    def make(**kw):
        h = Harness(context, executor=executor, **kw)
        made.append(h)
        h.wait_for_discovery()
        return h

    return make, made


@pytest.fixture(params=['single_threaded', 'events'])
def harness(context, request):
    """Build a Harness, once with each executor: for what the executor takes part in."""
    make, made = _harness_factory(context, request.param)
    try:
        yield make
    finally:
        for h in made:
            h.destroy()


@pytest.fixture
def harness_st(context):
    """Build a Harness with the SingleThreadedExecutor: for wiring the executor has no part in."""
    make, made = _harness_factory(context, 'single_threaded')
    try:
        yield make
    finally:
        for h in made:
            h.destroy()


def case_samples(case, n, period=1e-3):
    c = CASES[case]
    return [c.u_m(k * period) for k in range(n)]


def test_sim_time_stream_equals_offline_simulator(harness):
    """Lockstep /clock and displacement: the stream equals damper_sim fed the same samples."""
    h = harness()
    h.set_clock(T0_NS, expect_tick=True)  # nothing published before the first sample
    assert h.force == [] and h.node.stepper.counters.published == 0
    samples = case_samples(2, 400)  # 0.4 s of Case 2: both projections start inside it
    h.lockstep(samples)
    ref = run_samples(ModelParams(), [k * 1e-3 for k in range(len(samples))], samples)
    F_ref = ref['F_d'][::10]  # the node publishes once per 1 ms tick = every 10 steps
    E_u_ref, E_l_ref = ref['E_u'][::10], ref['E_l'][::10]
    assert len(h.force) == len(F_ref) == len(samples)
    scale = np.max(np.abs(F_ref))
    np.testing.assert_allclose(h.force, F_ref, rtol=1e-9, atol=1e-9 * scale)
    np.testing.assert_allclose(h.e_u, E_u_ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(h.e_l, E_l_ref, rtol=1e-9, atol=1e-12)
    # the run is not trivial: both gaps met a bound, the force is large
    assert ref['proj_u'].any() and ref['proj_l'].any() and scale > 100.0
    assert h.node.stepper.counters.steps == 10 * (len(samples) - 1)


def test_energy_every_decimates_the_energy_topics_only(harness_st):
    """With energy_every = 5: force every tick, energies with every 5th, equal to the replay's."""
    h = harness_st(overrides={'energy_every': 5})
    h.set_clock(T0_NS)
    samples = case_samples(2, 100)
    for k, u in enumerate(samples):
        h.send(u)
        h.set_clock(T0_NS + (k + 1) * 1_000_000)
    h.spin_until(
        lambda: len(h.force) == 100 and len(h.e_u) == len(h.e_l) == 20,
        5.0,
        '100 forces, 20 energies',
    )
    ref = run_samples(ModelParams(), [k * 1e-3 for k in range(len(samples))], samples)
    np.testing.assert_allclose(h.force, ref['F_d'][::10], rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(h.e_u, ref['E_u'][::10][::5], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(h.e_l, ref['E_l'][::10][::5], rtol=1e-9, atol=1e-12)


def test_input_mode_stream_equals_offline_simulator(harness):
    """Step on input: each sample steps by its own elapsed time and publishes; same numbers."""
    h = harness(overrides={'step_on': 'input'})
    # the SingleThreadedExecutor's callback takes each sample with its info; with the events
    # executor (whose callbacks cannot take the info) a raw wake-up subscription has the
    # Reader take it; both have the steady poll that releases the samples the clock holds
    assert (h.node.reader is None) == (h.node.wake is None) and h.node.timer is not None
    samples = case_samples(2, 300)
    h.lockstep_input(samples)
    ref = run_samples(ModelParams(), [k * 1e-3 for k in range(len(samples))], samples)
    assert len(h.force) == len(samples) == h.node.stepper.counters.published
    np.testing.assert_allclose(
        h.force, ref['F_d'][::10], rtol=1e-9, atol=1e-9 * np.max(np.abs(ref['F_d']))
    )
    np.testing.assert_allclose(h.e_l, ref['E_l'][::10], rtol=1e-9, atol=1e-12)


def test_namespace_and_remapping(harness_st):
    # the names are the point here: samples timed by receipt, so that one sample streams
    receipt = {'input_stamp': 'receipt'}
    h = harness_st(namespace='/rig/front_left', driver_ns='/rig/front_left', sim_time=False,
                   overrides=receipt)
    n = h.node
    assert n.sub.topic_name == '/rig/front_left/displacement'
    assert n.pub_force.topic_name == '/rig/front_left/force'
    assert n.pub_e_u.topic_name == '/rig/front_left/energy/upper'
    h.spin_until(
        lambda: '/rig/front_left/damper_node/reset'
        in dict(h.driver.get_service_names_and_types()),
        5.0,
        'the reset service under the namespace',
    )
    h.send(0.0)
    h.wait_outputs(3)
    h2 = harness_st(
        remaps=['displacement:=/shaker/position', 'force:=/shaker/load'],
        sim_time=False,
        overrides=receipt,
        topics={'displacement': '/shaker/position', 'force': '/shaker/load'},
    )
    assert (
        h2.node.sub.topic_name == '/shaker/position'
        and h2.node.pub_force.topic_name == '/shaker/load'
    )
    h2.send(0.0)
    h2.wait_outputs(3)


def _call(h, client, request, timeout=5.0):
    assert client.wait_for_service(timeout_sec=timeout)
    future = client.call_async(request)
    h.spin_until(future.done, timeout, 'service reply')
    return future.result()


def test_reset_service_refuses_a_jolt_and_restores_a_still_rod(harness_st):
    h = harness_st()
    h.set_clock(T0_NS)
    h.lockstep(case_samples(2, 120))
    n = h.node
    d = n.stepper.damper
    assert d.n > 0 and d.proj_counts[('u', -1)] > 0
    before = (d.n, d.U_u, d.V_u, d.U_l, d.V_l)
    client = h.driver.create_client(Trigger, '/damper_node/reset')
    reply = _call(h, client, Trigger.Request())  # the rod moves: the force would step
    assert not reply.success and reply.message.startswith('reset refused: it would step')
    assert (d.n, d.U_u, d.V_u, d.U_l, d.V_l) == before
    still = harness_st(namespace='/still', driver_ns='/still')
    still.set_clock(T0_NS)
    still.lockstep([0.02] * 50)  # held still from the start
    client = still.driver.create_client(Trigger, '/still/damper_node/reset')
    reply = _call(still, client, Trigger.Request())
    assert reply.success and 'initial values' in reply.message and 'u_m = 0.02' in reply.message
    d = still.node.stepper.damper
    assert d.n == 0 and d.V_u == 0.0 and d.V_l == 0.0
    assert d.U_u == pytest.approx(d.u_m) and d.U_l == pytest.approx(d.u_m)
    assert sum(d.proj_counts.values()) == 0 and d.ledger_u.residual == 0.0


def _set_params(h, params, timeout=5.0):
    client = h.driver.create_client(SetParameters, '/damper_node/set_parameters')
    req = SetParameters.Request(
        parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in params.items()]
    )
    return _call(h, client, req, timeout).results


@pytest.mark.parametrize(
    'name,value,needle',
    [
        # one per path: a spec's range (the core's check, each rule tested in
        # test_params.py), read-only and the type (rclpy's own); a coupled rule is pending
        # (test_coupled_parameters_set_one_at_a_time_apply_together)
        ('M_u', -1.0, "'M_u' = -1.0 is out of range; allowed range (0, inf) kg"),
        ('dt', 0.0005, 'read-only'),
        ('K_u', 'stiff', 'Wrong parameter type'),
    ],
)
def test_runtime_parameter_refusal_keeps_old_values(harness_st, name, value, needle):
    h = harness_st()
    h.set_clock(T0_NS)
    h.lockstep(case_samples(3, 20))
    before = h.node.get_parameter(name).value
    coef = h.node.stepper.damper.coef
    results = _set_params(h, {name: value})
    assert not results[0].successful and needle in results[0].reason, results[0].reason
    assert h.node.get_parameter(name).value == before
    h.lockstep(case_samples(3, 25)[20:], start_ns=T0_NS + 20 * 1_000_000)
    assert h.node.stepper.damper.coef is coef and h.all_outputs_finite()


def test_runtime_parameter_change_applies_from_next_tick(harness_st):
    h = harness_st()
    h.set_clock(T0_NS)
    h.lockstep(case_samples(3, 10))
    results = _set_params(h, {'K_u': 30000.0, 'rho': 835.0})
    assert all(r.successful for r in results)
    assert h.node.stepper.damper.coef.upper.K == 25240.0  # not yet: the next tick applies it
    h.lockstep(case_samples(3, 11)[10:], start_ns=T0_NS + 10 * 1_000_000)
    assert h.node.stepper.damper.coef.upper.K == 30000.0 and h.node.stepper.params.rho == 835.0


def test_diagnostics_content(harness):
    h = harness(overrides={'diagnostics_period': 0.1})
    h.set_clock(T0_NS)
    waiting = h.node.diagnostics()
    assert waiting.level == WARN and 'waiting' in waiting.message
    h.lockstep(case_samples(2, 300))
    h.spin_until(lambda: len(h.diag) >= 2, 5.0, '/diagnostics')  # the 0.1 s timer runs on sim time
    status = h.diag[-1].status[0]
    assert status.name == '/damper_node' and status.hardware_id == 'damper_ros'
    kv = {v.key: v.value for v in status.values}
    for key in (
        'input_rate_hz',
        'input_age_s',
        'tick_rate_hz',
        'substeps_per_tick',
        'overruns',
        'proj_upper_closed',
        'proj_upper_open',
        'proj_lower_closed',
        'proj_lower_open',
        'energy_residual_upper_J',
        'energy_residual_lower_J',
        'rejected_nonfinite',
        'rejected_displacement',
        'rejected_velocity',
        'lock',
        'state',
    ):
        assert key in kv, key
    assert int(kv['proj_upper_closed']) > 0  # 300 ms of Case 2 closes the upper gap
    assert kv['lock'] == 'false' and int(kv['substeps_per_tick']) == 10
    assert float(kv['tick_rate_hz']) == pytest.approx(1000.0, rel=0.02)  # per sim-time second
    assert float(kv['input_rate_hz']) == pytest.approx(1000.0, rel=0.02)
    assert status.level == OK and kv['state'] == 'running'


@pytest.mark.parametrize('step_on', ['timer', 'input'])
def test_diagnostics_follow_their_period_on_the_node_clock(harness, step_on):
    """
    Diagnostics come every diagnostics_period of ROS time, also after /clock went back.

    From the tick in timer mode, from a timer of their own in input mode.
    """
    h = harness(overrides={'diagnostics_period': 0.1, 'step_on': step_on})
    drive = h.lockstep if step_on == 'timer' else h.lockstep_input
    h.set_clock(T0_NS, expect_tick=False)
    drive(case_samples(2, 500))  # 0.5 s of sim time
    h.wait_diagnostics()
    assert 4 <= len(h.diag) <= 7, len(h.diag)  # 0.5 s / 0.1 s, give or take the first and the last
    back = T0_NS - 10_000_000_000
    h.set_clock(back, expect_tick=False)
    n0 = len(h.diag)
    drive([0.0] * 300, start_ns=back)  # 0.3 s on the new timeline
    h.wait_diagnostics()
    assert len(h.diag) - n0 >= 2


def test_node_time_is_ros_time_with_and_without_sim_time(harness_st):
    """
    The node's clock reading is ROS time, and follows use_sim_time switched at run time.

    Without sim time the node reads the wall clock directly.
    """
    h = harness_st(sim_time=False)
    n = h.node
    for _ in range(3):
        before = n.get_clock().now().nanoseconds
        mine = n.now_ns()
        after = n.get_clock().now().nanoseconds
        assert before <= mine <= after  # the same clock as rclpy's ROS time (the system clock)
    assert n.set_parameters([Parameter('use_sim_time', value=True)])[0].successful
    h.spin_until(lambda: h.pub_clock.get_subscription_count() >= 1, 10.0, '/clock discovery')
    h.set_clock(T0_NS, expect_tick=False)
    assert n.now_ns() == T0_NS
    assert n.set_parameters([Parameter('use_sim_time', value=False)])[0].successful
    assert abs(n.now_ns() - n.get_clock().now().nanoseconds) < 1_000_000_000


def test_joint_states_in_and_a_stamped_wrench_and_effort_command_out(harness):
    """The ros2_control wiring: /joint_states in, WrenchStamped and effort commands out."""
    from geometry_msgs.msg import WrenchStamped  # noqa: PLC0415
    from sensor_msgs.msg import JointState  # noqa: PLC0415
    from std_msgs.msg import Float64MultiArray  # noqa: PLC0415

    h = harness(overrides={
        'input_type': 'joint_state', 'joint_name': 'damper', 'wrench_topic': 'force_stamped',
        'wrench_frame': 'rod', 'wrench_axis': 'y', 'effort_topic': '/effort_controller/commands',
    })
    n = h.node
    assert n.sub.topic_name == '/joint_states' and n.stepper.times.mode == 'header'
    wrenches, efforts = [], []
    h.driver.create_subscription(WrenchStamped, 'force_stamped', wrenches.append, 100)
    h.driver.create_subscription(
        Float64MultiArray, '/effort_controller/commands', efforts.append, 100
    )
    pub = h.driver.create_publisher(JointState, 'joint_states', 10)
    h.spin_until(
        lambda: min(pub.get_subscription_count(), n.outputs.wrench.pub.get_subscription_count(),
                    n.outputs.effort.get_subscription_count(),
                    n.pub_force.get_subscription_count(),
                    h.pub_clock.get_subscription_count()) >= 1,
        10.0,
        'discovery of the ros2_control topics',
    )
    h.set_clock(T0_NS)
    samples = case_samples(2, 300)
    for k, u in enumerate(samples):
        stamp = T0_NS + k * 1_000_000 - 300_000  # sampled 0.3 ms before it is sent
        msg = JointState(name=['wheel', 'damper'], position=[0.5, u])
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        before = h._taken_count()
        pub.publish(msg)
        h.spin_until(lambda: h._taken_count() > before, 5.0, f'joint state {k}')
        h.set_clock(T0_NS + (k + 1) * 1_000_000)
    published = n.stepper.counters.published
    h.spin_until(lambda: len(wrenches) >= published and len(efforts) >= published
                 and len(h.force) >= published, 5.0, 'every output')
    ref = run_samples(ModelParams(), [k * 1e-3 for k in range(len(samples))], samples)
    t0 = T0_NS - 300_000
    dt = ModelParams().dt_ns
    stamps = [w.header.stamp.sec * 1_000_000_000 + w.header.stamp.nanosec for w in wrenches]
    idx = [(s - t0) // dt for s in stamps]
    F = [-w.wrench.force.y for w in wrenches]  # the force on the rod is -F_d
    scale = np.max(np.abs(ref['F_d']))
    np.testing.assert_allclose(F, ref['F_d'][idx], rtol=1e-9, atol=1e-9 * scale)
    assert F == h.force[:len(F)] and [-e.data[0] for e in efforts] == h.force[:len(efforts)]
    assert all(w.header.frame_id == 'rod' and w.wrench.force.x == 0.0 for w in wrenches)
    assert stamps == sorted(stamps) and stamps[-1] == t0 + 299 * 1_000_000  # the latest sample
    assert scale > 100.0 and len(wrenches) >= 299


# -- floods, silent failure modes (hardening) --------------------------------------------


def test_event_floods_are_rate_limited_and_counted(harness_st):
    """50 resets: 5 log lines per kind and window, the rest counted in the diagnostics."""
    h = harness_st(overrides={'diagnostics_period': 0.1})
    h.set_clock(T0_NS)
    h.lockstep(case_samples(2, 5))
    client = h.driver.create_client(Trigger, '/damper_node/reset')
    for _ in range(50):
        assert _call(h, client, Trigger.Request()).success
    assert h.node.events.suppressed == 45
    h.set_clock(T0_NS + 400_000_000)  # a diagnostics period on the node's clock
    h.wait_diagnostics()
    kv = {v.key: v.value for v in h.diag[-1].status[0].values}
    assert kv['log_lines_suppressed'] == '45'


def test_no_clock_with_sim_time_is_reported(harness_st):
    """use_sim_time and no /clock: a steady-clock watchdog publishes WARN diagnostics."""
    h = harness_st(overrides={'diagnostics_period': 0.2})
    h.spin_until(
        lambda: any('no /clock' in m.status[0].message for m in h.diag), 5.0, 'the watchdog'
    )
    status = next(m.status[0] for m in h.diag if 'no /clock' in m.status[0].message)
    assert status.level == WARN and h.node.stepper.counters.published == 0


def test_wrong_type_and_incompatible_publishers_are_reported(harness_st):
    from rclpy.qos import qos_profile_sensor_data  # noqa: PLC0415
    from std_msgs.msg import Float32, String  # noqa: PLC0415

    import rclpy  # noqa: PLC0415

    h = harness_st(overrides={'diagnostics_period': 0.1}, sim_time=False)
    # a participant allows one type per topic: the odd ones each have their own
    others = []
    for msg_type in (String, Float32):
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=int(os.environ['ROS_DOMAIN_ID']))
        node = rclpy.create_node('odd_publisher', context=ctx)
        node.create_publisher(msg_type, 'displacement', 10)
        others.append((ctx, node))
    h.driver.create_publisher(Float64, 'displacement', qos_profile_sensor_data)  # best effort

    def reported() -> bool:
        if not h.diag:
            return False
        kv = {v.key: v.value for v in h.diag[-1].status[0].values}
        return (kv['input_publishers_wrong_type'] == '2'
                and kv['input_publishers_incompatible_qos'] == '1'
                # the graph knows an endpoint before the name of its node
                and h.diag[-1].status[0].message.count('/odd_publisher') == 2)

    h.spin_until(reported, 10.0, 'the odd publishers in the diagnostics')
    status = h.diag[-1].status[0]
    assert status.level == WARN
    assert 'std_msgs/msg/String' in status.message and 'std_msgs/msg/Float32' in status.message
    assert 'best effort' in status.message and '/test_driver' in status.message
    assert '/odd_publisher' in status.message, status.message
    assert len(h.node.graph.logged) == 3  # each logged once
    for ctx, node in others:
        node.destroy_node()
        ctx.try_shutdown()


def test_coupled_parameters_set_one_at_a_time_apply_together(harness_st, monkeypatch):
    """
    ros2 param load sets a file's parameters one at a time, in the file's order.

    {R_u0: 0.003, R_u1: 0.004} with the current R_u1 = 0.0023: R_u0 alone breaks
    R_u1 > R_u0, so it waits (WARN, the model keeps the old geometry) and both apply at once
    with R_u1; in the other order each is consistent as it comes.  A change whose partner
    never comes is restored after the timeout.
    """
    h = harness_st()
    coef = h.node.stepper.damper.coef
    results = _set_params(h, {'R_u0': 0.003})  # one call per parameter, as ros2param does
    assert results[0].successful  # (rclpy passes no reason on success: the status says it)
    assert h.node.pending.status().startswith('pending: R_u0 = 0.003')
    assert 'R_u1 > R_u0' in h.node.pending.status()
    status = h.node.diagnostics()
    h.node._send_diagnostics(status)
    assert status.level == WARN and 'pending: R_u0 = 0.003' in status.message
    h.set_clock(T0_NS)
    h.lockstep(case_samples(3, 5))
    assert h.node.stepper.damper.coef is coef  # the model keeps the last consistent set
    assert all(r.successful for r in _set_params(h, {'R_u1': 0.004}))
    h.lockstep(case_samples(3, 6)[5:], start_ns=T0_NS + 5 * 1_000_000)
    p = h.node.stepper.params
    assert (p.R_u0, p.R_u1) == (0.003, 0.004) and h.node.pending.status() is None
    # the other order: each consistent on its own
    assert all(r.successful for r in _set_params(h, {'R_u1': 0.005}))
    assert all(r.successful for r in _set_params(h, {'R_u0': 0.0045}))
    assert h.node.pending.status() is None
    # a partner that never comes: restored after the timeout, with one line
    import damper_ros.core.params as params  # noqa: PLC0415

    monkeypatch.setattr(params, 'PENDING_TIMEOUT_S', 0.05)
    assert _set_params(h, {'R_u0': 0.006})[0].successful
    time.sleep(0.1)
    h.node._send_diagnostics(h.node.diagnostics())
    assert h.node.pending.status() is None and h.node.get_parameter('R_u0').value == 0.0045


@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='timer slack is a Linux prctl')
def test_the_node_sets_the_timer_slack_that_threads_started_after_it_inherit(harness_st):
    """timer_slack is set on the thread that starts the node; later threads inherit it."""
    before = timer_slack_ns()
    try:
        assert set_timer_slack(50e-6) is None and timer_slack_ns() == 50_000
        harness_st(overrides={'timer_slack': 2e-6})
        assert timer_slack_ns() == 2_000
        # the events executor starts its timer thread after the node: it inherits the slack
        seen = []
        thread = threading.Thread(target=lambda: seen.append(timer_slack_ns()))
        thread.start()
        thread.join()
        assert seen == [2_000]
        harness_st(overrides={'timer_slack': 0.0})  # 0: the slack is left as it is
        assert timer_slack_ns() == 2_000
    finally:
        set_timer_slack(before * 1e-9)
