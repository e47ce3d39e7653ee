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


"""The HIL rows: each live force against the offline model on the true samples (``hil``)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from typing import NamedTuple, Optional

from damper_ros.core.params import ModelParams
from damper_ros.core.rigrecord import read_rig_record
from damper_ros.core.simulate import run_samples
import numpy as np

from .processes import Probe, start_process, stop_process, target_command
from .report import Table


#: A status this long after the last sample's instant still reports on the stream (ns): the
#: input goes stale (WARN) only after the node's input_timeout, 0.1 s, of silence.
_REPORT_AFTER_NS = 50_000_000


class _HilListener:
    """A separate process's view of the node: every WrenchStamped force, with its model time."""

    def __init__(self) -> None:
        import rclpy  # noqa: PLC0415
        from diagnostic_msgs.msg import DiagnosticArray  # noqa: PLC0415
        from geometry_msgs.msg import WrenchStamped  # noqa: PLC0415
        from rclpy.executors import SingleThreadedExecutor  # noqa: PLC0415

        self.rclpy = rclpy
        rclpy.init()
        self.node = rclpy.create_node('damper_bench_listener')
        self.forces: list[tuple[int, float, int]] = []  # (model time ns, F_d N, receipt ns)
        self.diag: dict[str, str] = {}
        # (stamp ns, level, state) of every status: what the node said, and when
        self.levels: list[tuple[int, int, str]] = []
        self.sub = self.node.create_subscription(
            WrenchStamped, 'force_stamped', self._on_force, 10000
        )
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)

    def _on_force(self, msg) -> None:
        stamp = msg.header.stamp
        self.forces.append(
            (stamp.sec * 1_000_000_000 + stamp.nanosec, -msg.wrench.force.z, time.time_ns())
        )

    def _on_diag(self, msg) -> None:
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        for st in msg.status:
            if st.hardware_id == 'damper_ros':
                self.diag = {kv.key: kv.value for kv in st.values}
                self.levels.append((stamp, ord(st.level), self.diag.get('state', '')))

    def reported(self, first_ns: int, last_ns: int) -> bool:
        """
        Return True if a status from the first to the last sample's instant was WARN or ERROR.

        The statuses before the first sample (WARN: waiting for it) and after the stream (WARN:
        input stale once the rig has stopped) say nothing about the stream; a status within
        ``_REPORT_AFTER_NS`` of the last sample still counts what happened before it.
        """
        return any(level >= 1 for stamp, level, state in self.levels
                   if first_ns <= stamp <= last_ns + _REPORT_AFTER_NS and state != 'waiting')

    spin_until = Probe.wait_for
    close = Probe.close


#: The rows of the hil table: (label, node parameters, rig arguments, what is required).
#: ``gates``: max error <= 5 %, p99.9 <= 2 % of the offline max |F| and the first force
#: within one period + 20 ms, in every repetition; ``reported``: a publisher the node cannot
#: time to the gates must be reported (WARN or ERROR) with no force beyond 1.05x the offline
#: maximum; ``source``: the clock must fall back to the source stamps; ``compare``: a
#: comparison row (what timing by the source stamps or the arrival alone gives), not judged.
#: A rig that publishes a sample this long after its sampling instant stalled (s): the node's
#: stale bound (``input_timeout``, its default), beyond which a timer-mode node holds u_m.
RIG_STALL_S = 0.1
#: A 100 Hz JointState rig that stalls 230 ms every second, then sends its backlog.
_STALLING_JOINT_STATE_RIG = ('--type', 'joint_state', '--rate', '100', '--stall-every', '1.0',
                             '--stall', '0.23')
_HIL_ROWS = (
    ('clock, timer, 1 kHz', ('input_stamp:=clock', 'step_on:=timer'), (), 'gates'),
    ('clock, input, 1 kHz', ('input_stamp:=clock', 'step_on:=input'), (), 'gates'),
    ('header (JointState), timer, 1 kHz', ('input_type:=joint_state', 'step_on:=timer'),
     ('--type', 'joint_state'), 'gates'),
    ('header (JointState), input, 1 kHz', ('input_type:=joint_state', 'step_on:=input'),
     ('--type', 'joint_state'), 'gates'),
    ('clock, timer, 100 Hz', ('input_stamp:=clock', 'step_on:=timer'), ('--rate', '100'),
     'gates'),
    ('clock, input, 100 Hz', ('input_stamp:=clock', 'step_on:=input'), ('--rate', '100'),
     'gates'),
    # the same rig under SCHED_FIFO, as a HIL controller runs: beside a busy core one at the
    # normal policy wakes late, and its samples are stamped late (the young clock's line
    # through its first four or five samples then places a sample more than a model step
    # late, where Case 2's force jumps by a fifth of its maximum at every 100 Hz sample)
    ('clock, timer, 100 Hz, the rig at real-time priority',
     ('input_stamp:=clock', 'step_on:=timer'), ('--rate', '100', '--priority', '50'), 'gates'),
    ('header (JointState), input, 100 Hz', ('input_type:=joint_state', 'step_on:=input'),
     ('--type', 'joint_state', '--rate', '100'), 'gates'),
    # the rig stalls beyond the stale bound and sends its backlog: every sample a force at
    # its stamp in input mode; in timer mode the stall itself is input nobody knows
    ('header (JointState), input, 100 Hz, the rig stalls 230 ms a second',
     ('input_type:=joint_state', 'step_on:=input'), _STALLING_JOINT_STATE_RIG, 'gates'),
    ('header (JointState), timer, 100 Hz, the rig stalls 230 ms a second',
     ('input_type:=joint_state', 'step_on:=timer'), _STALLING_JOINT_STATE_RIG, 'reported'),
    ("the rig's oscillator 1 % fast, clock, input", ('input_stamp:=clock', 'step_on:=input'),
     ('--rate-error', '0.01'), 'gates'),
    ('rho 835 (real oil), clock, timer', ('input_stamp:=clock', 'step_on:=timer', 'rho:=835.0'),
     (), 'gates'),
    ('a 200 ms pause, clock, input', ('input_stamp:=clock', 'step_on:=input'),
     ('--pause', '1.0:0.2'), 'reported'),
    ('the header clock steps 1 s, input', ('input_type:=joint_state', 'step_on:=input'),
     ('--type', 'joint_state', '--header-step', '1.0:1.0'), 'reported'),
    ('the header clock 1 % fast, input', ('input_type:=joint_state', 'step_on:=input'),
     ('--type', 'joint_state', '--header-skew', '0.01'), 'reported'),
    ('irregular publisher, clock, timer', ('input_stamp:=clock', 'step_on:=timer'),
     ('--irregular',), 'source'),
    ('source stamps alone, input', ('input_stamp:=source', 'step_on:=input'), (), 'compare'),
    ('receipt alone, input', ('input_stamp:=receipt', 'step_on:=input'), (), 'compare'),
)


#: The machine states of the hil section: as it is, and with one core kept busy.
HIL_LOADS = ('quiet', 'loaded')


class HilChoice(NamedTuple):
    """Which rows, machine states and repetitions the hil section runs (None: its own)."""

    rows: Optional[tuple[str, ...]] = None
    loads: Optional[tuple[str, ...]] = None
    reps: Optional[int] = None


def hil_choice(rows: Optional[list[str]], loads: Optional[list[str]],
               reps: Optional[int]) -> Optional[HilChoice]:
    """Return the choice of ``--hil-row``, ``--hil-load``, ``--hil-reps`` (None: all of it)."""
    if rows is None and loads is None and reps is None:
        return None
    labels = [r[0] for r in _HIL_ROWS]
    for label in rows or ():
        if label not in labels:
            raise ValueError(f'--hil-row {label!r}: no such row; the rows are '
                             + '; '.join(repr(x) for x in labels))
    if reps is not None and reps < 1:
        raise ValueError(f'--hil-reps {reps}: at least 1')
    return HilChoice(tuple(rows) if rows else None, tuple(loads) if loads else None, reps)


def _hil_run(listener: _HilListener, env: dict, node_args: tuple, rig_args: tuple,
             duration: float, tmp: str, seed: int) -> dict:
    """One run: the node, the rig, the listener; each force against the offline model."""
    from damper_ros.core.simulate import force_error  # noqa: PLC0415

    listener.forces.clear()
    listener.diag = {}
    listener.levels = []
    params = {'rho': 835.0} if any(a.startswith('rho:=') for a in node_args) else {}
    node_extra = ['-p', 'wrench_topic:=force_stamped', '-p', 'diagnostics_period:=0.25']
    for a in node_args:
        node_extra += ['-p', a]
    proc = start_process(target_command('damper', 'events', tuple(node_extra)), env)
    record = os.path.join(tmp, 'rig.csv')
    try:
        if not listener.spin_until(lambda: listener.sub.get_publisher_count() >= 1, 20.0):
            raise RuntimeError('the node did not come up')
        rig = start_process(
            ['damper_ros.ros.rig', '--case', '2', '--duration', str(duration),
             '--late-share', '0.05', '--late-max', '0.002', '--seed', str(seed),
             '--record', record, *rig_args],
            env,
        )
        listener.spin_until(lambda: rig.poll() is not None, duration + 60.0)
        rig_err = stop_process(rig)
        if rig.returncode != 0:
            raise RuntimeError(f'the rig failed: {rig_err[-300:]}')
        listener.spin_until(lambda: False, 0.6)  # the last forces and a diagnostics period
    finally:
        stop_process(proc)
    forces = list(listener.forces)
    listener.spin_until(lambda: False, 0.3)  # what was in flight: not the next run's
    rec = read_rig_record(record)
    t_true, u_true = rec.t_ns, rec.u_m
    model = ModelParams.from_mapping(params)
    ref = run_samples(model, (t_true - t_true[0]) * 1e-9, u_true)
    scale = float(np.max(np.abs(ref['F_d'])))
    f = np.array(forces, dtype=float) if forces else np.zeros((0, 3))
    t_model = (f[:, 0] - t_true[0]) * 1e-9
    valid = (t_model >= 0.0) & (t_model <= (t_true[-1] - t_true[0]) * 1e-9)
    err = force_error(ref['t'], ref['F_d'], t_model[valid], f[valid, 1], model.dt) / scale
    strict = np.abs(f[valid, 1] - np.interp(t_model[valid], ref['t'], ref['F_d'])) / scale
    dump = os.environ.get('DAMPER_BENCH_HIL_DUMP')
    if dump:  # for a look at the worst messages: the forces, the reference, the rig's record
        np.savez(dump, f=np.array(forces, dtype=np.int64), t_true=t_true, u_true=u_true,
                 ref_t=ref['t'], ref_F=ref['F_d'])
    # the forces the rig's stream was answered by: from the first to the last sample's time
    window = (f[:, 2] >= f[0, 2]) & (f[:, 2] <= t_true[-1]) if len(f) else valid
    span_s = (t_true[-1] - f[0, 2]) * 1e-9 if len(f) else 0.0
    d = listener.diag
    rate = 1e9 / float(np.median(np.diff(t_true))) if len(t_true) > 1 else 1000.0
    # input mode: each force at its sample's time; how far after the sampling instant
    late_us = np.zeros(0)
    if len(f) and not any(a == 'step_on:=timer' for a in node_args):
        j = np.clip(np.searchsorted(t_true, f[:, 0].astype(np.int64)), 1, len(t_true) - 1)
        near = np.where(np.abs(t_true[j] - f[:, 0]) < np.abs(t_true[j - 1] - f[:, 0]), j, j - 1)
        late_us = (f[:, 0] - t_true[near]) * 1e-3
    return {
        'n': int(valid.sum()),
        'max': float(err.max()) if err.size else math.nan,
        'p999': float(np.percentile(err, 99.9)) if err.size else math.nan,
        'strict_max': float(strict.max()) if strict.size else math.nan,
        'largest': float(np.max(np.abs(f[valid, 1]))) if err.size else math.nan,
        'offline': scale,
        'ratio': float(np.max(np.abs(f[:, 1]))) / scale if len(f) else math.nan,
        'ticks': float(window.sum() / (span_s * 1000.0)) if span_s > 0 else math.nan,
        'first_s': (f[0, 2] - t_true[0]) * 1e-9 if len(f) else math.inf,
        'period_s': 1.0 / rate,
        'samples': len(t_true),
        'accepted': int(d.get('samples_accepted', '-1')),
        'forces': len(f),
        'in_use': d.get('input_stamp_in_use', '?'),
        'placed_by': d.get('sample_clock_placed_by', '-'),
        'least_us': d.get('sample_clock_least_delay_us', '-'),
        'late_med_us': float(np.median(late_us)) if late_us.size else math.nan,
        'late_max_us': float(np.max(np.abs(late_us))) if late_us.size else math.nan,
        'reported': listener.reported(int(t_true[0]), int(t_true[-1])),
        'rig_delay_s': rec.longest_delay_ns() * 1e-9,
    }


def _rig_stalled(r: dict, timer: bool) -> bool:
    """
    Return whether the rig stalled in a timer-mode run: a sample published after the stale bound.

    By the rig's own record (its publish call against the sampling instant).  In timer mode
    the ticks of such a gap go by with no sample of it, input nobody knows: the stalling
    rig's timer row, judged 'reported'.  Input mode steps through the backlog, so its gates
    hold.
    """
    return timer and r['rig_delay_s'] > RIG_STALL_S


def _hil_verdict(kind: str, r: dict, timer: bool) -> tuple[bool, str]:
    """Return whether a run meets its row's requirement, and why (for the table)."""
    if kind == 'gates' and _rig_stalled(r, timer):
        kind = 'reported'
    if kind == 'gates':
        ok = (r['max'] <= 0.05 and r['p999'] <= 0.02
              and r['first_s'] <= r['period_s'] + 0.02
              and (r['ticks'] >= 0.99 if timer
                   else r['forces'] == r['accepted'] >= 0.99 * r['samples']))
        return ok, 'gates'
    if kind == 'reported':
        return r['reported'] and r['ratio'] <= 1.05, 'reported, in range'
    if kind == 'source':
        return r['reported'] and r['in_use'] == 'source', 'falls back to source'
    return True, '-'


def _lateness(results: list) -> str:
    """Return the worst repetition's median and the largest time after sampling, us."""
    med = max(r['late_med_us'] for r in results)
    top = max(r['late_max_us'] for r in results)
    return '-' if math.isnan(med) else f'{med:.0f} / {top:.0f}'


def _timed_by(r: dict) -> str:
    """Return what timed the samples: the clock with what placed them and the delay off."""
    if r['in_use'] != 'clock':
        return r['in_use']
    return f"clock: {r['placed_by']} (least delay {r['least_us']} us)"


def bench_hil(quick: bool, env: dict, choice: Optional[HilChoice] = None) -> Table:
    """
    HIL timing: every force against the model at the samples' true times, repeated.

    ``choice``: only some rows or machine states, or another number of repetitions.
    """
    import tempfile  # noqa: PLC0415

    choice = choice or HilChoice()
    duration = 2.0 if quick else 3.0
    loads = choice.loads or (('quiet',) if quick else HIL_LOADS)
    reps = {'gates': 1 if quick else 5, 'reported': 1 if quick else 2, 'source': 1 if quick else 2,
            'compare': 1}
    if choice.reps is not None:
        reps = dict.fromkeys(reps, choice.reps)
    rows = [r for r in _HIL_ROWS if choice.rows is None or r[0] in choice.rows]
    table = Table(
        'HIL timing: every force against the model at its own model time (Case 2, a rig '
        f'process, 5 % of samples 0-2 ms late, {duration:g} s per run; the worst repetition)',
        ['row', 'machine', 'runs met', 'max error', 'p99.9 error', 'max error (strict)',
         'largest / offline max', 'first force [ms]', 'ticks published', 'forces / accepted',
         'time after sampling [us], median / largest', 'timed by'],
    )
    listener = _HilListener()
    burner = None
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for load in [x for x in HIL_LOADS if x in loads]:  # quiet first
                if load == 'loaded':  # a background process keeps one of the cores busy
                    burner = subprocess.Popen([sys.executable, '-c', 'while True: pass'])
                for label, node_args, rig_args, kind in rows:
                    timer = 'step_on:=timer' in node_args
                    results = [_hil_run(listener, env, node_args, rig_args, duration, tmp,
                                        11 + rep) for rep in range(reps[kind])]
                    verdicts = [_hil_verdict(kind, r, timer)[0] for r in results]
                    worst = max(results, key=lambda r: (r['max'], r['p999']))
                    missed = [r for r, ok in zip(results, verdicts) if not ok]
                    met_text = f'{sum(verdicts)} of {len(verdicts)}'
                    if missed and kind == 'gates':
                        met_text += (f" ({sum(r['reported'] for r in missed)} of the "
                                     f'{len(missed)} others reported)')
                    stalls = [r['rig_delay_s'] for r in results if _rig_stalled(r, timer)]
                    if stalls and kind == 'gates':
                        met_text += (f'; {len(stalls)} in which the rig stalled (a sample '
                                     f'{max(stalls) * 1e3:.0f} ms late), judged as reported')
                    table.rows.append([
                        label, load, met_text,
                        f"{worst['max'] * 100:.2f} %", f"{worst['p999'] * 100:.2f} %",
                        f"{worst['strict_max'] * 100:.2f} %",
                        f"{max(r['ratio'] for r in results):.2f}",
                        f"{max(r['first_s'] for r in results) * 1e3:.1f}",
                        f"{min(r['ticks'] for r in results) * 100:.1f} %" if timer else '-',
                        f"{worst['forces']} / {worst['accepted']}" if not timer else '-',
                        _lateness(results) if not timer else '-',
                        _timed_by(worst),
                    ])
                    if kind != 'compare':
                        what = _hil_verdict(kind, worst, timer)[1]
                        table.target(f'{label}, {load}: {what} in every repetition',
                                     f'{sum(verdicts)} of {len(verdicts)}', all(verdicts))
                if burner is not None:
                    burner.kill()
                    burner.wait()
                    burner = None
    finally:
        if burner is not None:
            burner.kill()
            burner.wait()
        listener.close()
    table.notes += [
        ('measured as a rig sees it: `damper_rig` (a separate process) samples Case 2 on its '
         'own clock and publishes each sample then, 5 % of them after an extra 0-2 ms; '
         '`damper_node` (a process, events executor) publishes WrenchStamped stamped with each '
         "force's model time; this benchmark's listener (a third process) records every one."),
        ("error: each force against `damper_sim` (the offline model) fed the rig's true "
         '(sampling instant, value) pairs, as a share of the offline max abs F: the distance to '
         'the offline force over its model time +- one step (a model time is defined to one '
         'step; the force jumps within a step at every sample: docs/SAMPLE_CLOCK.md); strict: '
         'interpolated at the model time itself.  Only model times within the stream count.'),
        ("time after sampling (input mode): each force's model time less the true sampling "
         "instant of its sample; timed by: for the clock, what placed the samples (the writer's "
         "source stamps while they are the node's clock, else the receipts) and the least "
         "transport delay taken off the receipts, from the node's diagnostics."),
        ('runs met: repetitions that meet the row: gates = max <= 5 %, p99.9 <= 2 %, the first '
         'force within one period + 20 ms of the first sample, >= 99 % of the ticks (timer) or '
         'one force per accepted sample (input); reported = WARN/ERROR diagnostics during the '
         'stream (from its first sample to 50 ms after its last: not the WARN of waiting for '
         'the first sample, nor the input going stale after the rig stops) and no force '
         'beyond 1.05x the offline maximum; in brackets, how many of the runs that miss the '
         'gates were so reported.  The columns give the worst repetition.'),
        ("the rig's own stalls: a timer-mode repetition in which the rig published a sample "
         f'more than {RIG_STALL_S * 1e3:g} ms (the stale bound) after its sampling instant, by '
         'its own record (--record: the publish call against the instant), is judged as the '
         "stalling rig's timer row is, reported: the ticks of that gap go by with no sample of "
         'it (input nobody knows), u_m held and WARN; the runs met count says how many.  Input '
         'mode steps through the backlog, so its gates hold there.'),
        ("the oscillator row: the rig samples 1 % faster than it believes (its programme's time "
         'runs fast too); the header rows: its JointState header clock steps 1 s forward at 1 s, '
         'or runs 1 % fast.  A Float64 writer clock that steps or skews cannot be made with '
         'rclpy (it sets no DDS source stamp): those rows are in the simulated matrix '
         '(test/test_sample_matrix.py).  loaded: a background Python process keeps one of the '
         '2 cores busy.'),
    ]
    return table
