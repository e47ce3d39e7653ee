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
``damper_managed_node``: the damper node as a managed (lifecycle) node.

The same interfaces as ``damper_node`` (:mod:`damper_ros.ros.node`), brought up and down
by the transitions of the ROS 2 managed-node design (design.ros2.org, "Managed nodes"),
on ``rclpy.lifecycle``:

* ``configure``: declares and checks the parameters (the files and ``-p`` overrides of the
  command line), builds the model, the publishers (lifecycle publishers) and ``~/reset``.
  Parameters that cannot be used fail the transition with the same one line as
  ``damper_node``'s start-up, and the node stays unconfigured.
* ``activate``: subscribes the input and starts the timers; forces are published.
* ``deactivate``: the input and the timers stop; nothing is stepped or published and the
  model keeps its state.  Samples published meanwhile are not received (the subscription
  is gone); at the next ``activate`` the first sample is a resumption after a stale gap
  (the model is translated by the jump, no velocity impulse: the stream policy of
  :mod:`damper_ros.core.stream`).
* ``cleanup``: releases the model, the publishers and the service.  The parameters stay
  declared (ROS 2 cannot undeclare a read-only one): the next ``configure`` checks their
  current values, those set by ``ros2 param set`` while unconfigured included, and builds
  the model from them.
* ``shutdown`` (from any state) releases everything.

Each transition is logged.  The process spins the ``executor`` parameter's default: the
executor is the process's, chosen before the first ``configure`` reads the parameters.
"""

from __future__ import annotations

from typing import Any, Callable

from rclpy.lifecycle import LifecycleNodeMixin, LifecycleState, TransitionCallbackReturn

from .node import DamperNode
from .parameters import check_strict, ParameterStartupError
from ..core.params import NODE_NAME, SPECS

__all__ = ['DamperManagedNode']

SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE


class DamperManagedNode(LifecycleNodeMixin, DamperNode):
    """The damper node whose configuration and stepping follow the lifecycle transitions."""

    AUTOSTART = False

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        DamperNode.__init__(self, node_name, **kwargs)
        LifecycleNodeMixin.__init__(self, enable_communication_interface=True)
        #: the unknown parameter names of the command line for the joints given (entry.py):
        #: warnings at configure, fatal with strict_parameters
        self.unknown_of: Callable[[tuple], list[str]] = lambda joints: []
        self.configured = False
        self.last_error = ''

    @property
    def executor_name(self) -> str:
        """Return the default executor: chosen before the first configure, for every one."""
        return SPECS['executor'].default

    def _output(self, msg_type: Any, topic: str, **kwargs: Any) -> Any:
        return self.create_lifecycle_publisher(msg_type, topic, 10, **kwargs)

    def _transition(self, name: str, state: LifecycleState) -> None:
        self.get_logger().info(f'lifecycle: {name} (from {state.label})')

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Declare and check the parameters and build the model; FAILURE with one line."""
        self._transition('configure', state)
        try:
            self.configure()
            self.configured = True
            unknown = self.unknown_of(self.parameters.joints)
            check_strict(unknown, self.stepper.settings.strict_parameters)
            for note in unknown:
                self.get_logger().warning(note)
        except ParameterStartupError as exc:
            self.last_error = f'invalid parameters: {exc}'
            self.get_logger().error(self.last_error)
            self._release()  # what configure built, if it got through
            return FAILURE
        self.last_error = ''
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Enable the publishers, subscribe the input and start stepping."""
        self._transition('activate', state)
        result = super().on_activate(state)
        self.start()
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop the input and the timers, disable the publishers; the model is kept."""
        self._transition('deactivate', state)
        self.stop()
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release the model, the publishers, the service and the parameters."""
        self._transition('cleanup', state)
        self._release()
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop and release whatever the state holds."""
        self._transition('shutdown', state)
        self.stop()
        self._release()
        return super().on_shutdown(state)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Recover to unconfigured: stop and release (a transition callback raised)."""
        self._transition('error', state)
        self.stop()
        self._release()
        return SUCCESS

    def _release(self) -> None:
        if not self.configured:
            return
        for pub in self.outputs.publishers + [self.pub_diag]:
            self.destroy_lifecycle_publisher(pub)
        for srv in self.reset_services:
            self.destroy_service(srv)
        self.parameters.release()
        self.stepper = None
        self.configured = False
