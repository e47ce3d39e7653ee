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
A test driver for damper_node, in-process with real rclpy and DDS (no launch files).

``Harness`` builds the node under test (``damper_node``'s class, or the managed one) and a
driver node in one Context, spins
a SingleThreadedExecutor with deadlines (never a bare sleep), publishes
``displacement`` and ``/clock`` and records everything the node publishes.
"""

from __future__ import annotations

import math
import time
from typing import Callable, Optional

from builtin_interfaces.msg import Time
from damper_ros.ros.node import DamperNode
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64

T0_NS = 1_000_000_000_000  # sim-time origin, 1000 s


class Harness:
    def __init__(
        self,
        context,
        overrides: Optional[dict] = None,
        sim_time: bool = True,
        namespace: str = '',
        remaps: Optional[list[str]] = None,
        driver_ns: str = '',
        topics: Optional[dict] = None,
        executor: str = 'single_threaded',
        node_class: type = DamperNode,
    ) -> None:
        self.context = context
        # the node is built for the executor that spins it (its input path depends on it)
        overrides = {'executor': executor, **(overrides or {})}
        params = [Parameter(k, value=v) for k, v in overrides.items()]
        if sim_time:
            params.append(Parameter('use_sim_time', value=True))
        cli = ['--ros-args'] + sum((['-r', r] for r in (remaps or [])), []) if remaps else None
        self.node = node_class(
            context=context, parameter_overrides=params, namespace=namespace, cli_args=cli
        )
        self.driver = Node('test_driver', context=context, namespace=driver_ns)
        t = {
            'displacement': 'displacement',
            'force': 'force',
            'energy/upper': 'energy/upper',
            'energy/lower': 'energy/lower',
            **(topics or {}),
        }
        self.pub_u = self.driver.create_publisher(Float64, t['displacement'], 10)
        self.pub_clock = self.driver.create_publisher(Clock, '/clock', 10)
        self.force: list[float] = []
        self.e_u: list[float] = []
        self.e_l: list[float] = []
        self.diag: list[DiagnosticArray] = []
        self.driver.create_subscription(
            Float64, t['force'], lambda m: self.force.append(m.data), 100
        )
        self.driver.create_subscription(
            Float64, t['energy/upper'], lambda m: self.e_u.append(m.data), 100
        )
        self.driver.create_subscription(
            Float64, t['energy/lower'], lambda m: self.e_l.append(m.data), 100
        )
        self.driver.create_subscription(DiagnosticArray, '/diagnostics', self.diag.append, 10)
        if executor == 'events':
            from rclpy.experimental import EventsExecutor

            self.executor = EventsExecutor(context=context)
        else:
            self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.driver)
        self.sim_ns = None
        self._diag_before = 0

    # -- spinning -----------------------------------------------------------
    def spin_until(
        self, cond: Callable[[], bool], timeout: float = 5.0, what: str = 'condition'
    ) -> None:
        deadline = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > deadline:
                raise TimeoutError(f'timed out after {timeout} s waiting for {what}')
            self.executor.spin_once(timeout_sec=0.01)

    def wait_diagnostics(self, timeout: float = 5.0) -> None:
        """Spin until every /diagnostics message the node published has arrived."""
        self.spin_until(
            lambda: len(self.diag) >= self.node.diagnostics_published - self._diag_before,
            timeout,
            'the diagnostics in flight',
        )

    def wait_for_discovery(self, timeout: float = 10.0) -> None:
        n = self.node
        self.spin_until(
            lambda: (
                (self.pub_u.get_subscription_count() >= 1 or n.sub.topic_name.endswith('states'))
                and n.pub_force.get_subscription_count() >= 1
                and n.pub_e_u.get_subscription_count() >= 1
                and n.pub_e_l.get_subscription_count() >= 1
                and n.pub_diag.get_subscription_count() >= 1
            ),
            timeout,
            'discovery between the node and the driver',
        )
        # diagnostics published before the driver's subscription matched never arrive
        self._diag_before = n.diagnostics_published - len(self.diag)
        if self.sim_ns is not None or self.node.get_parameter('use_sim_time').value:
            self.spin_until(
                lambda: self.pub_clock.get_subscription_count() >= 1, timeout, '/clock discovery'
            )

    # -- driving -------------------------------------------------------------
    def set_clock(self, t_ns: int, expect_tick: bool = True) -> None:
        """Publish /clock = t_ns; spin until the node's clock (and timer, if expected) is there."""
        ticks = self.node.stepper.counters.ticks
        msg = Clock(clock=Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000))
        self.pub_clock.publish(msg)
        self.sim_ns = t_ns
        self.spin_until(
            lambda: self.node.get_clock().now().nanoseconds == t_ns, 5.0, f'clock {t_ns}'
        )
        if expect_tick:
            self.spin_until(
                lambda: self.node.stepper.counters.ticks > ticks, 5.0, f'tick at {t_ns}'
            )

    def send(self, u: float, expect: str = 'accepted') -> None:
        """Publish one sample and spin until the node has counted it (accepted or a rejection)."""
        before = self._taken_count()
        self.pub_u.publish(Float64(data=u))
        self.spin_until(lambda: self._taken_count() > before, 5.0, f'sample {u!r}')

    def _taken_count(self) -> int:
        """Return the samples the node has taken (taking the waiting ones now)."""
        self.node.take_samples()  # what the node's next tick would do first
        return self.node.stepper.counters.received  # (held ones included)

    def wait_outputs(self, count: int, timeout: float = 5.0) -> None:
        self.spin_until(
            lambda: min(len(self.force), len(self.e_u), len(self.e_l)) >= count,
            timeout,
            f'{count} outputs',
        )

    def lockstep(self, samples, period_ns: int = 1_000_000, start_ns: int = T0_NS) -> None:
        """Sample k is sent, then /clock advances to start + (k+1) period: one tick per sample."""
        for k, u in enumerate(samples):
            self.send(u)
            self.set_clock(start_ns + (k + 1) * period_ns)
            self.wait_outputs(self.node.stepper.counters.published)

    def lockstep_input(self, samples, period_ns: int = 1_000_000, start_ns: int = T0_NS) -> None:
        """Step on input: /clock moves to start + k period, then sample k is sent and answered."""
        for k, u in enumerate(samples):
            self.set_clock(start_ns + k * period_ns, expect_tick=False)
            self.send(u)
            self.wait_outputs(self.node.stepper.counters.published)

    def all_outputs_finite(self) -> bool:
        return all(math.isfinite(x) for x in self.force + self.e_u + self.e_l)

    def destroy(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.driver.destroy_node()
