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

"""The node's ``/diagnostics`` status, built from the live stepper's health and counters."""

from __future__ import annotations

import math
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import ReliabilityPolicy

from ..core.multistream import JOINT_COUNTS, JOINT_REJECTIONS, MultiStepper
from ..core.params import NodeSettings
from ..core.stream import LiveStepper, StreamCounters, WARN

__all__ = ['build_status', 'GraphCheck', 'joint_statuses', 'raise_to']


def build_status(
    name: str,
    stepper: LiveStepper,
    now_ns: int,
    period: StreamCounters,
    span_s: float,
    topic: str,
    publishers: int,
) -> DiagnosticStatus:
    """Return the status at ``now_ns``: ``period`` holds the counts of the last ``span_s``."""
    health = stepper.health(now_ns, period)
    level, msgs = health.level, list(health.messages)
    if health.state == 'waiting':
        msgs = [f'waiting for the first sample on {topic}']
    if publishers > 1:
        level = max(level, WARN)
        msgs.append(f"{publishers} publishers on {topic}: only the first writer's samples are "
                    'taken')
    s = stepper.counters
    rate = lambda count: count / span_s if span_s > 0 else 0.0  # noqa: E731
    latest = stepper.latest
    age = (now_ns - latest[0]) * 1e-9 if latest is not None else math.nan
    lag = stepper.lag_ns(now_ns)
    stamps = stepper.times.state()
    kv = {
        'state': health.state,
        'input_type': stepper.settings.input_type,
        'input_stamp': stamps.mode,
        'input_stamp_in_use': stamps.in_use,
        'input_stamp_state': stamps.state,
        'input_stamp_last_transition': stamps.last_transition,
        'input_rate_hz': f'{rate(period.accepted):.1f}',
        'sample_clock_rate_hz': f'{stamps.rate_hz:.3f}',
        'sample_clock_bend_us': f'{stamps.bend_ns * 1e-3:.1f}',
        'sample_clock_placed_by': stamps.placed_by,
        'sample_clock_least_delay_us': f'{stamps.least_delay_ns * 1e-3:.1f}',
        'sample_clock_resyncs': str(stamps.resyncs),
        'stamp_offset_us': f'{stamps.offset_ns * 1e-3:.1f}',
        'stale_bound_s': f'{stepper.stale_ns * 1e-9:.4g}',
        'input_age_s': f'{age:.4f}' if math.isfinite(age) else 'none',
        'samples_lost': str(s.samples_lost),
        'samples_held': str(s.samples_held),
        'samples_held_now': str(stamps.held),
        'samples_foreign': str(s.samples_foreign),
        'time_relabels': str(s.time_shifts),
        'step_on': stepper.settings.step_on,
        'tick_rate_hz': f'{rate(period.ticks):.1f}',
        'publish_rate_hz': f'{rate(period.published):.1f}',
        'ticks_caught_up': str(s.ticks_caught_up),
        'ticks_skipped': str(s.ticks_skipped),
        'substeps_per_tick': str(stepper.substeps_last),
        'steps_per_s': f'{rate(period.steps):.0f}',
        'overruns': str(s.overruns),
        'dropped_steps': str(s.dropped_steps),
        'input_publishers': str(publishers),
        'samples_received': str(s.received),
        'duplicate_samples': str(s.duplicates),
        'samples_accepted': str(s.accepted),
        'rejected_nonfinite': str(s.rejected_nonfinite),
        'rejected_displacement': str(s.rejected_displacement),
        'rejected_velocity': str(s.rejected_velocity),
        'rejected_order': str(s.rejected_order),
        'rejected_message': str(s.rejected_message),
        'rejected_stamp': str(s.rejected_stamp),
        'ticks_waiting_for_clock': str(s.ticks_waiting),
        **{k: str(v) for k, v in stepper.projections().items()},
        **_model_values(stepper),
        'model_lag_s': f'{lag * 1e-9:.4f}' if lag is not None else 'none',
        'ticks_without_sample': str(s.ticks_without_sample),
        'ticks_with_several_samples': str(s.ticks_with_several),
        'reanchors': str(s.reanchors),
        'rewinds': str(s.rewinds),
        'stale_episodes': str(s.stale_episodes),
        'clock_jumps': str(s.clock_jumps),
        'model_faults': str(s.model_faults),
        'forces_clamped': str(s.forces_clamped),
    }
    status = DiagnosticStatus(
        level=bytes([level]),
        name=name,
        message='; '.join(msgs or ['running']),
        hardware_id='damper_ros',
    )
    status.values = [KeyValue(key=k, value=v) for k, v in kv.items()]
    return status


def _model_values(stepper: LiveStepper) -> dict[str, str]:
    """Return the model's figures: a damper's ledgers and gaps, or N dampers' lock and count."""
    d = stepper.damper
    locked = stepper.anchored and d.locked
    if isinstance(stepper, MultiStepper):  # each damper's figures are in its own status
        return {'dampers': str(stepper.N), 'lock': 'true' if locked else 'false',
                'model_time_s': f'{d.t:.4f}'}
    return {
        'energy_residual_upper_J': f'{d.ledger_u.residual:.6g}',
        'energy_residual_lower_J': f'{d.ledger_l.residual:.6g}',
        'projection_defect_upper_J': f'{d.ledger_u.P:.6g}',
        'projection_defect_lower_J': f'{d.ledger_l.P:.6g}',
        'lock': 'true' if locked else 'false',
        'lock_steps': str(d.lock_steps),
        'gap_upper_m': f'{d.t_u:.6g}',
        'gap_lower_m': f'{d.t_l:.6g}',
        'model_time_s': f'{d.t:.4f}',
    }


def joint_statuses(name: str, stepper: MultiStepper, counts: Any,
                   period: StreamCounters) -> list[DiagnosticStatus]:
    """
    Return one status per damper of a multi-damper node, named ``<name>/<joint>``.

    ``counts``: each joint's counts of the last period (rows
    ``JOINT_COUNTS``); ``period``: the stream's counts of that period.
    """
    bank = stepper.damper
    E_u, E_l = bank.energies()
    res_u, res_l = bank.batch.residuals()
    gap_u, gap_l = bank.gaps()
    locks = bank.lock_flags()
    latest = stepper.latest
    out = []
    for j, joint in enumerate(stepper.joints):
        health = stepper.joint_health(j, counts[:, j], period)
        kv = {
            'joint': joint,
            'state': health.state,
            'u_m': f'{latest[1][j]:.6g}' if latest is not None else 'none',
            'energy_upper_J': f'{E_u[j]:.6g}',
            'energy_lower_J': f'{E_l[j]:.6g}',
            'energy_residual_upper_J': f'{res_u[j]:.6g}',
            'energy_residual_lower_J': f'{res_l[j]:.6g}',
            'gap_upper_m': f'{gap_u[j]:.6g}',
            'gap_lower_m': f'{gap_l[j]:.6g}',
            'lock': 'true' if stepper.anchored and locks[j] else 'false',
            'lock_steps': str(int(bank.lock_steps[j])),
            **{key: str(v) for key, v in bank.proj_of(j).items()},
            **{(f'rejected_{row}' if row in JOINT_REJECTIONS else f'forces_{row}'): str(int(c))
               for row, c in zip(JOINT_COUNTS, stepper.joint_counts[:, j])},
        }
        status = DiagnosticStatus(level=bytes([health.level]), name=f'{name}/{joint}',
                                  message='; '.join(health.messages or [health.state]),
                                  hardware_id='damper_ros')
        status.values = [KeyValue(key=k, value=v) for k, v in kv.items()]
        out.append(status)
    return out


class GraphCheck:
    """
    What the ROS graph shows of the node's input: the odd publishers, the /clock count.

    A publisher on the input topic of another type, or best effort against the node's
    reliable subscription, never matches: it is invisible to ``input_publishers``.  The graph
    gives each publisher's type and QoS; such publishers are counted and named (WARN), and
    logged once each (:attr:`logged`).  With sim time, more than one ``/clock`` publisher is a
    WARN too.  ``graph``: the node, for its graph queries only.
    """

    def __init__(self, graph: Node, topic: str, settings: NodeSettings) -> None:
        self.graph, self.topic = graph, topic
        self.expected = ('sensor_msgs/msg/JointState' if settings.input_type == 'joint_state'
                         else 'std_msgs/msg/Float64')
        self.reliable = settings.input_qos != 'sensor_data'
        self.logged: set = set()  # (topic, publisher) already logged

    def _odd_publishers(self) -> tuple[list, list]:
        wrong, incompatible = [], []
        for info in self.graph.get_publishers_info_by_topic(self.topic):
            who = f'{info.node_namespace.rstrip("/")}/{info.node_name}'
            if info.topic_type != self.expected:
                wrong.append(f'{who} ({info.topic_type})')
            elif self.reliable and info.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT:
                incompatible.append(f'{who} (best effort)')
        return wrong, incompatible

    def add(self, status: DiagnosticStatus, clock: Any, suppressed: int) -> DiagnosticStatus:
        """
        Add the graph's findings to ``status``.

        ``clock``: the /clock watchdog with sim time (its state goes in too), else None;
        ``suppressed``: the event log's count of lines it held back.
        """
        level, msgs, kv = ord(status.level), [], {}
        topic = self.topic
        wrong, incompatible = self._odd_publishers()
        for label, found in (('of another type than ' + self.expected, wrong),
                             ('with a QoS that cannot match (the node is reliable)',
                              incompatible)):
            if found:
                level = max(level, WARN)
                msgs.append(f"{len(found)} publishers on {topic} {label}: {', '.join(found)}")
                for who in found:
                    # logged once each, by name: the graph knows an endpoint before its name
                    if '_UNKNOWN_' not in who and (topic, who) not in self.logged:
                        self.logged.add((topic, who))
                        self.graph.get_logger().warning(
                            f'publisher on {topic} {label}: {who}; its messages never reach '
                            'the node')
        kv['input_publishers_wrong_type'] = str(len(wrong))
        kv['input_publishers_incompatible_qos'] = str(len(incompatible))
        if clock is not None:
            clocks = self.graph.count_publishers('/clock')
            kv['clock_publishers'] = str(clocks)
            kv['clock_state'] = clock.state
            kv['clock_last_transition'] = clock.last_transition
            if clocks > 1:
                level = max(level, WARN)
                msgs.append(f'{clocks} publishers on /clock: sim time jumps between them')
        kv['log_lines_suppressed'] = str(suppressed)
        if msgs:
            status.level = bytes([level])
            status.message = '; '.join(([status.message] if status.message != 'running'
                                        else []) + msgs)
        status.values = list(status.values) + [KeyValue(key=k, value=v) for k, v in kv.items()]
        return status


def raise_to(status: DiagnosticStatus, level: int, text: str, first: bool = False
             ) -> DiagnosticStatus:
    """Return ``status`` at least at ``level``, ``text`` after (``first``: before) its message."""
    status.level = bytes([max(level, ord(status.level))])
    if status.message == 'running':
        status.message = text
    else:
        status.message = f'{text}; {status.message}' if first else f'{status.message}; {text}'
    return status
