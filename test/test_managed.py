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

"""damper_managed_node: its transitions driven through the lifecycle services, real rclpy."""

import math

from damper_ros.core.params import ModelParams
from damper_ros.core.simulate import run_samples
from damper_ros.ros.managed import DamperManagedNode
from damper_ros.ros.node import DamperNode
from damper_ros.ros.parameters import ParameterStartupError
from harness import Harness, T0_NS
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
import numpy as np
import pytest
from rclpy.parameter import Parameter
from test_node import case_samples


class Lifecycle:
    """The lifecycle services of /damper_node, called from the harness's driver node."""

    def __init__(self, h: Harness) -> None:
        self.h = h
        self.change = h.driver.create_client(ChangeState, '/damper_node/change_state')
        self.get = h.driver.create_client(GetState, '/damper_node/get_state')
        h.spin_until(lambda: self.change.service_is_ready() and self.get.service_is_ready(),
                     10.0, 'the lifecycle services')

    def _call(self, client, request):
        future = client.call_async(request)
        self.h.spin_until(future.done, 10.0, f'{client.srv_name}')
        return future.result()

    def transition(self, transition: int) -> bool:
        return self._call(self.change, ChangeState.Request(
            transition=Transition(id=transition))).success

    def state(self) -> str:
        return self._call(self.get, GetState.Request()).current_state.label


@pytest.fixture
def managed(context):
    made = []

    def make(**kwargs):
        h = Harness(context, node_class=DamperManagedNode, executor='events', **kwargs)
        made.append(h)
        return h, Lifecycle(h)

    try:
        yield make
    finally:
        for h in made:
            h.destroy()


def _count(h, what, topic, n):
    h.spin_until(lambda: getattr(h.driver, what)(topic) == n, 10.0, f'{n} {what} {topic}')


def test_transitions_configure_activate_deactivate_cleanup_shutdown(managed):
    """Each transition does what it says; the active stream equals the offline model."""
    h, lc = managed()
    node = h.node
    assert lc.state() == 'unconfigured'
    assert not node.has_parameter('K_u') and h.driver.count_publishers('/force') == 0
    # configure: parameters and outputs, no input, nothing stepped
    assert lc.transition(Transition.TRANSITION_CONFIGURE) and lc.state() == 'inactive'
    assert node.get_parameter('K_u').value == ModelParams().K_u
    _count(h, 'count_publishers', '/force', 1)
    assert h.driver.count_subscribers('/displacement') == 0
    # activate: the stream of damper_node, equal to damper_sim of the same samples
    assert lc.transition(Transition.TRANSITION_ACTIVATE) and lc.state() == 'active'
    h.wait_for_discovery()
    h.set_clock(T0_NS)
    samples = case_samples(2, 300)
    h.lockstep(samples)
    ref = run_samples(ModelParams(), [k * 1e-3 for k in range(len(samples))], samples)
    F_ref = ref['F_d'][::10]
    assert len(h.force) == len(samples) and np.max(np.abs(F_ref)) > 100.0
    np.testing.assert_allclose(h.force, F_ref, rtol=1e-9, atol=1e-9 * np.max(np.abs(F_ref)))
    # deactivate: the input goes, nothing steps or publishes, the model keeps its state
    assert lc.transition(Transition.TRANSITION_DEACTIVATE) and lc.state() == 'inactive'
    _count(h, 'count_subscribers', '/displacement', 0)
    d = node.stepper.damper
    held = (d.u_m, d.U_u, d.V_u, d.U_l, d.V_l, node.stepper.counters.steps)
    published = len(h.force)
    end_ns = T0_NS + len(samples) * 1_000_000
    for k in range(1, 21):  # 20 ms of /clock: no tick runs, nothing is published
        h.set_clock(end_ns + k * 1_000_000, expect_tick=False)
    assert (d.u_m, d.U_u, d.V_u, d.U_l, d.V_l, node.stepper.counters.steps) == held
    assert len(h.force) == published
    # activate again: the same model resumes (translated by the jump, no impulse)
    assert lc.transition(Transition.TRANSITION_ACTIVATE) and lc.state() == 'active'
    assert node.stepper.damper is d
    h.wait_for_discovery()
    more = case_samples(2, 350)[300:]
    h.lockstep(more, start_ns=end_ns + 20 * 1_000_000)
    assert len(h.force) > published and all(math.isfinite(f) for f in h.force)
    # cleanup: model and outputs released; a parameter set meanwhile is the next model's
    assert lc.transition(Transition.TRANSITION_DEACTIVATE)
    assert lc.transition(Transition.TRANSITION_CLEANUP) and lc.state() == 'unconfigured'
    assert node.stepper is None
    _count(h, 'count_publishers', '/force', 0)
    node.set_parameters([Parameter('K_u', value=30000.0)])
    assert lc.transition(Transition.TRANSITION_CONFIGURE) and lc.state() == 'inactive'
    assert node.stepper.params.K_u == 30000.0 and node.stepper.damper is not d
    assert lc.transition(Transition.TRANSITION_INACTIVE_SHUTDOWN) and lc.state() == 'finalized'
    _count(h, 'count_publishers', '/force', 0)


def test_invalid_parameters_fail_configure_with_the_node_s_one_line(managed, context):
    """K_u < 0: configure fails (unconfigured), with the reason damper_node stops with."""
    with pytest.raises(ParameterStartupError) as plain:
        DamperNode(context=context, parameter_overrides=[Parameter('K_u', value=-1.0)])
    h, lc = managed(overrides={'K_u': -1.0})
    for _ in range(2):  # and again: nothing half-declared stays from the first attempt
        assert not lc.transition(Transition.TRANSITION_CONFIGURE)
        assert lc.state() == 'unconfigured'
        assert h.node.last_error == f'invalid parameters: {plain.value}'
        assert 'K_u' in h.node.last_error and '\n' not in h.node.last_error


def test_a_managed_vehicle_configures_its_joints_and_releases_them(managed):
    """joint_names in the managed node: per-joint topics and services come and go."""
    h, lc = managed(overrides={'input_type': 'joint_state', 'joint_names': ['fl', 'rr'],
                               'rr.K_u': 40000.0})
    node = h.node
    for _ in range(2):  # configure, cleanup, configure again: the parameters stay declared
        assert lc.transition(Transition.TRANSITION_CONFIGURE) and lc.state() == 'inactive'
        assert [p.K_u for p in node.stepper.params] == [25240.0, 40000.0]
        _count(h, 'count_publishers', '/rr/force', 1)
        services = {n for n, _ in h.driver.get_service_names_and_types()}
        assert {'/damper_node/fl/reset', '/damper_node/rr/reset'} <= services
        assert lc.transition(Transition.TRANSITION_CLEANUP) and lc.state() == 'unconfigured'
        _count(h, 'count_publishers', '/rr/force', 0)
    assert node.get_parameter('rr.K_u').value == 40000.0
