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
``damper_node``: the rclpy adapter around the model core.

Subscribes ``displacement`` (std_msgs/Float64, u_m in m) or, with ``input_type:
joint_state``, ``joint_states`` (sensor_msgs/JointState); each sample is timed by
``input_stamp``.  On a timer at ``publish_rate`` (or at each sample, ``step_on: input``)
it steps the model to the latest sample and publishes ``force`` (F_d of (2.9), N;
positive while extending, i.e. the sign of the velocity: a resistance), ``energy/upper``
and ``energy/lower`` (E of (3.5), J), and optionally a WrenchStamped stamped with the
force's model time and an effort command (both -F_d, the force on the rod);
``/diagnostics`` about once a second; service ``~/reset``.

All names are relative, so ``-r __ns:=/rig/front_left`` and remaps work.
No physics and no stream policy here: they are :mod:`damper_ros.core.model` and
:mod:`damper_ros.core.stream`; what is published when, and with which sign and stamp, is
:mod:`damper_ros.core.outputs`; the parameters' rules are
:class:`~damper_ros.ros.parameters.ParameterBinding`'s.
"""

from __future__ import annotations

from functools import partial
import time
from typing import Any, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from ._rclpy_compat import clock_now_ns
from .diagnostics import build_status, GraphCheck, joint_statuses, raise_to
from .parameters import first_line, ParameterBinding, ParameterStartupError
from .publishers import DamperOutputs, JointOutputs
from .reader import float64_of, joint_state_of, Reader
from .slack import set_timer_slack
from ..core.eventlog import EventLog
from ..core.jointstate import JointStateReader
from ..core.multistream import MultiStepper
from ..core.outputs import ClockWatchdog, DiagnosticsSchedule, receipt_ns
from ..core.params import ModelParams, NODE_NAME, NodeSettings
from ..core.stream import ERROR, LiveStepper, Output, WARN

__all__ = ['DamperNode']

#: Input mode: the period of the steady poll that backs up the wake-up subscription,
#: releases the samples the sample clock holds when nothing comes after them, and answers a
#: first sample no second one followed (``FIRST_WAIT_NS``, 15 ms: with this poll within the
#: 20 ms beyond one period that a first force may take), s.
WAKE_POLL_S = 0.005
#: The longest one call takes samples before it returns to the executor, s: a stop request
#: (SIGINT) is honoured within about this at any input rate.
TAKE_BUDGET_S = 0.1


def _input_qos(settings: NodeSettings) -> QoSProfile:
    """Return the input's QoS: reliable (default) or sensor-data best effort, our depth."""
    best_effort = settings.input_qos == 'sensor_data'
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=settings.input_depth,
                      reliability=(ReliabilityPolicy.BEST_EFFORT if best_effort
                                   else ReliabilityPolicy.RELIABLE))


class DamperNode(Node):
    """The damper as a live force source; see the module docstring for the interfaces."""

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        try:
            super().__init__(node_name, **kwargs)
        except ParameterException as exc:  # e.g. use_sim_time of the wrong type
            raise ParameterStartupError(first_line(exc)) from None
        self.reader = self.sub = self.wake = self.timer = self.diag_timer = None
        self.watchdog = self.stepper = None
        if self.AUTOSTART:
            self.configure()
            self.start()

    #: Configure and start in ``__init__`` (the managed node waits for its transitions).
    AUTOSTART = True

    @property
    def executor_name(self) -> str:
        """Return the executor that spins the node (main() builds it; the input path is its)."""
        return self.stepper.settings.executor

    def _output(self, msg_type: Any, topic: str, **kwargs: Any) -> Any:
        """Create an output publisher, depth 10 (the managed node's are lifecycle publishers)."""
        return self.create_publisher(msg_type, topic, 10, **kwargs)

    def configure(self) -> None:
        """Declare and check the parameters, build the model, the outputs and ``~/reset``."""
        # every event line through a rate limit: no peer can drive the log (see eventlog.py)
        self.events = EventLog(self._log_event, time.monotonic)
        self.parameters = ParameterBinding(self, self._apply, self.events, time.monotonic)
        self.pending = self.parameters.pending
        params, settings = self.parameters.params, self.parameters.settings
        self._clock = self.get_clock()  # ROS time: /clock with use_sim_time
        joints = self.parameters.joints
        if joints:  # N dampers behind one JointState (core/multistream.py)
            self.stepper = MultiStepper(self.parameters.joint_params, settings, joints,
                                        log=self.events, sim_time=self.parameters.sim_time)
        else:
            self.stepper = LiveStepper(params, settings, log=self.events,
                                       sim_time=self.parameters.sim_time)
        self._period_mark = self.stepper.counters.copy()
        self._joint_mark = self.stepper.joint_counts.copy() if joints else None
        self._last_diag_ns: Optional[int] = None
        self.diagnostics_published = 0
        self._joint = settings.input_type == 'joint_state'
        self._joint_reader = JointStateReader()  # a JointState's bytes, read in place
        make = lambda msg_type, topic: self._output(msg_type, topic)  # noqa: E731
        self.outputs = (JointOutputs(make, settings, joints) if joints
                        else DamperOutputs(make, settings))
        self.pub_force = getattr(self.outputs, 'force', None)  # one damper's, for its tests
        self.pub_e_u = getattr(self.outputs, 'e_u', None)
        self.pub_e_l = getattr(self.outputs, 'e_l', None)
        # without rclpy's default QoS-event handlers: each one is a waitable that the
        # SingleThreadedExecutor visits on every spin
        self.pub_diag = self._output(
            DiagnosticArray, '/diagnostics',
            event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))
        self.reset_services = [self.create_service(Trigger, '~/reset', self._on_reset)] + [
            # one per joint: ~/<joint>/reset
            self.create_service(Trigger, f'~/{j}/reset', partial(self._on_reset, joint=j))
            for j in joints]
        self.schedule = DiagnosticsSchedule(settings.diagnostics_period)
        # with sim time, a watchdog on the steady clock: without /clock nothing else runs
        self.clock_watchdog = ClockWatchdog(self.events)
        self.get_logger().info(
            f'damper model ready: dt = {params.dt:g} s, publish_rate = '
            f'{settings.publish_rate:g} Hz')

    def start(self) -> None:
        """Subscribe the input and start the timers: from now on the model steps and publishes."""
        settings = self.stepper.settings
        # before the executor's timer thread exists: it inherits this thread's slack
        refused = set_timer_slack(settings.timer_slack)
        if refused:
            self.events(WARN, refused)
        msg_type, topic = (JointState, 'joint_states') if self._joint else (Float64,
                                                                            'displacement')
        input_mode, qos = self.stepper.input_mode, _input_qos(settings)
        if input_mode and self.executor_name == 'single_threaded':
            # this executor hands each message with its info as it arrives
            self.reader = None
            self.sub = self.create_subscription(msg_type, topic, self._on_message, qos)
        else:
            # taken by the tick (timer mode), or when a wake-up subscription says a message is
            # there (input mode with the events executor, whose callbacks cannot take the
            # message info): see reader.py
            self.reader = self.sub = Reader(self, msg_type, topic, qos)
        self.graph = GraphCheck(self, self.sub.topic_name, settings)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        # timer mode: a tick at publish_rate steps and publishes (and sends the diagnostics:
        # one timer less in the executor's wait set); input mode: every sample does
        if not input_mode:
            self.timer = self.create_timer(settings.tick_ns * 1e-9, self._on_tick)
        else:
            if self.reader is not None:
                # the executor runs this callback as a message arrives (raw bytes, never
                # deserialised; best effort, depth 1: a lost wake-up is made good by the next
                # one, or by the steady poll below); it takes every message with its info
                wake_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                                      reliability=ReliabilityPolicy.BEST_EFFORT)
                self.wake = self.create_subscription(
                    msg_type, topic, lambda _raw: self.take_samples(), wake_qos, raw=True)
            # steady (whatever /clock does): takes what a wake-up missed, and releases the
            # samples the sample clock holds when no sample after them comes
            self.timer = self.create_timer(WAKE_POLL_S, self._on_poll, clock=steady)
            self.diag_timer = self.create_timer(settings.diagnostics_period,
                                                self._publish_diagnostics)
        self.watchdog = (self.create_timer(settings.diagnostics_period, self._check_clock,
                                           clock=steady) if self.parameters.sim_time else None)
        self.get_logger().info(f"stepping: waiting for '{self.sub.topic_name}'")

    def stop(self) -> None:
        """Stop the timers and the input: nothing steps or publishes, the model is kept."""
        for timer in (self.timer, self.diag_timer, self.watchdog):
            if timer is not None:
                self.destroy_timer(timer)
        if self.wake is not None:
            self.destroy_subscription(self.wake)
        if self.reader is not None:
            self.reader.destroy()
        elif self.sub is not None:
            self.destroy_subscription(self.sub)
        self.reader = self.sub = self.wake = self.timer = self.diag_timer = None
        self.watchdog = None

    def _apply(self, values: dict, model_changed: bool) -> None:
        self.stepper.update_settings(NodeSettings.from_mapping(values))
        if model_changed:
            self.stepper.set_params(self.parameters.joint_params if self.parameters.joints
                                    else ModelParams.from_mapping(values))

    # -- time, input and output ------------------------------------------------------
    def now_ns(self) -> int:
        """Return the node clock's time (ROS time: /clock with use_sim_time), ns."""
        # without sim time ROS time is the system clock (rcl reads CLOCK_REALTIME)
        return clock_now_ns(self._clock) if self.parameters.sim_time else time.time_ns()

    def _log_event(self, level: int, message: str) -> None:
        # one call site per severity: rclpy's logger refuses a severity change at a call site
        logger = self.get_logger()
        if level >= ERROR:
            logger.error(message)
        elif level == WARN:
            logger.warning(message)
        else:
            logger.info(message)

    def _on_message(self, msg: Any, info: dict) -> None:
        """Hand a sample to the stepper with its stamps; publish the output of input mode."""
        now = self.now_ns()
        receipt = receipt_ns(info['received_timestamp'], now, self.parameters.sim_time)
        source, seq = info['source_timestamp'], info['publication_sequence_number']
        if self._joint:
            js = joint_state_of(msg, self._joint_reader)
            _, outs = self.stepper.on_joint_state(
                js.name, js.position, js.sec * 1_000_000_000 + js.nanosec, receipt,
                source, seq, now, nanosec=js.nanosec, layout=js.layout)
        else:
            _, outs = self.stepper.on_message(float64_of(msg), receipt, source, seq, now_ns=now)
        for out in outs:
            self._publish(out)

    def take_samples(self) -> None:
        """Hand every waiting sample to the stepper now (the tick does it first)."""
        if self.reader is not None:
            for msg, info in self.reader.take(self.stepper.settings.input_depth, TAKE_BUDGET_S):
                self._on_message(msg, info)

    def _on_poll(self) -> None:
        self.take_samples()
        for out in self.stepper.poll(self.now_ns()):
            self._publish(out)

    def _on_tick(self) -> None:
        self.take_samples()
        now = self.now_ns()
        for out in self.stepper.poll(now):
            self._publish(out)
        for out in self.stepper.on_tick(now):
            self._publish(out)
        # after the tick's forces: the status (0.2-0.4 ms to build and publish) never delays one
        if self.schedule.due(now):
            self._publish_diagnostics()

    def _publish(self, out: Output) -> None:
        self.outputs.publish(out, self.stepper.counters.published)

    def destroy_node(self) -> None:
        """Stop (the reader is not the node's own entity), then destroy the node."""
        self.stop()
        super().destroy_node()

    # -- service and diagnostics -----------------------------------------------------
    def _on_reset(self, request: Trigger.Request, response: Trigger.Response,
                  joint: Optional[str] = None) -> Trigger.Response:
        """Reset the model, or one joint's (the core refuses a reset that would jolt the rig)."""
        st = self.stepper
        response.success, response.message = (
            st.reset(self.now_ns()) if joint is None else st.reset_joint(joint))
        if not response.success:
            self.events(WARN, response.message)
        return response

    def diagnostics(self) -> DiagnosticStatus:
        """Return the node's status: level, message and the figures a rig operator needs."""
        now = self.now_ns()
        span = (now - self._last_diag_ns) * 1e-9 if self._last_diag_ns is not None else 0.0
        status = build_status(self.get_fully_qualified_name(), self.stepper, now,
                              self.stepper.counters.minus(self._period_mark), span,
                              self.sub.topic_name, self.sub.get_publisher_count())
        clock = self.clock_watchdog if self.parameters.sim_time else None
        return self.graph.add(status, clock, self.events.suppressed)

    def _check_clock(self) -> None:
        """With sim time: publish WARN diagnostics while /clock does not advance."""
        stopped = self.clock_watchdog.check(self.now_ns())
        if stopped:
            self._send_diagnostics(raise_to(self.diagnostics(), WARN, stopped, first=True))

    def _publish_diagnostics(self) -> None:
        self._send_diagnostics(self.diagnostics())

    def _send_diagnostics(self, status: DiagnosticStatus) -> None:
        self.parameters.expire()
        pending = self.pending.status()
        if pending:
            raise_to(status, WARN, pending)
        statuses = [status]
        if self._joint_mark is not None:  # one status per damper
            counts = self.stepper.joint_counts
            statuses += joint_statuses(status.name, self.stepper, counts - self._joint_mark,
                                       self.stepper.counters.minus(self._period_mark))
            self._joint_mark = counts.copy()
        self._period_mark = self.stepper.counters.copy()
        self._last_diag_ns = self.now_ns()
        msg = DiagnosticArray(status=statuses)
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(msg)
        self.diagnostics_published += 1
