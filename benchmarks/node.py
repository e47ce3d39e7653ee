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


"""The node under load, over DDS: CPU against the bare plumbing, callbacks (section ``node``)."""

from __future__ import annotations

import statistics
import time
from typing import Callable

from damper_ros.core.backend import compiled_available
from damper_ros.core.cases import CASES
from damper_ros.core.params import NodeSettings
from damper_ros.core.stream import LiveStepper
import numpy as np

from .processes import Probe, start_process, stop_process, target_command
from .report import spread_text, Table


def bench_node_cpu(quick: bool, env: dict) -> Table:
    window = 2.0 if quick else 5.0
    # the machine's run-to-run spread is several points: the target's pair (damper_node, bare
    # plumbing) gets the most repetitions; the rows that split or vary it fewer
    reps = 1 if quick else 10
    reps_aux = 1 if quick else 4
    table = Table(
        'Node CPU at publish_rate 1000 Hz, dt 1e-4 (10 steps per tick), 1 kHz input; '
        f'{window:g} s windows',
        [
            'process',
            'executor',
            'CPU [% of one core]',
            'above the bare plumbing [points]',
            'ticks/s seen by a listener',
            'tick period p50 / p99 / max [ms]',
        ],
    )
    results: dict[tuple[str, str], list[tuple[float, float, list[float]]]] = {}
    probe = Probe()
    try:
        # interleaved (damper, bare, damper, bare, ...) so that the machine's drift hits both
        # alike; "above the bare plumbing" is the median of the paired differences
        for executor in ('events', 'single_threaded'):
            for rep in range(reps):
                for kind in ('damper', 'damper_e10', 'damper_receipt', 'nomodel', 'bare3',
                             'bare1'):
                    if kind in ('damper_e10', 'damper_receipt', 'nomodel', 'bare1') and (
                        executor != 'events' or rep >= reps_aux
                    ):
                        continue
                    proc = start_process(target_command(kind, executor), env)
                    rig = start_process(
                        [
                            'damper_ros.ros.rig',
                            '--case',
                            '2',
                            '--rate',
                            '1000',
                            '--duration',
                            str(window + 4),
                            '--wait-for',
                            '',
                        ],
                        env,
                    )
                    try:
                        cpu = probe.cpu_of(proc.pid, window, kind)
                        arr = np.array([a for a, _ in probe.arrivals], dtype=float)
                        periods = np.diff(arr) * 1e-6
                        results.setdefault((kind, executor), []).append(
                            (cpu, len(arr) / window, list(periods))
                        )
                    finally:
                        stop_process(rig)
                        stop_process(proc)
                        probe.arrivals.clear()
    finally:
        probe.close()
    names = {
        'damper': 'damper_node',
        'damper_e10': 'damper_node, energy_every:=10 (energies at 100 Hz)',
        'damper_receipt': (
            'damper_node, input_stamp:=receipt (peer: the node without its sample clock)'
        ),
        'nomodel': (
            "damper_node with the model's stepping a no-op (peer: the node minus its model)"
        ),
        'bare3': 'bare plumbing (timer, sub, 3 pubs)',
        'bare1': 'bare plumbing, 1 publisher (force only)',
    }
    for (kind, executor), runs in results.items():
        cpus = [r[0] for r in runs]
        bare = results.get(('bare3', executor))
        above = (
            spread_text([c - b[0] for c, b in zip(cpus, bare)], '{:+.1f}')
            if bare and kind.startswith('damper')
            else '-'
        )
        periods = np.concatenate([r[2] for r in runs])
        jit = (
            f'{np.percentile(periods, 50):.3f} / {np.percentile(periods, 99):.3f} /'
            f' {periods.max():.1f}'
            if len(periods)
            else '-'
        )
        table.rows.append(
            [
                names[kind],
                executor,
                spread_text(cpus, '{:.1f}'),
                above,
                spread_text([r[1] for r in runs], '{:.0f}'),
                jit,
            ]
        )
    table.notes += [
        (
            'CPU from /proc/<pid>/stat (user + system) over the window; the rig and the listener'
            ' are separate processes.'
        ),
        (
            "the tick period is the listener's inter-arrival time of `force`: it includes the"
            " transport's jitter."
        ),
        (
            f'{reps} interleaved repetitions of damper_node and the bare plumbing ({reps_aux} of'
            " the other rows, interleaved with the first of them); 'above the bare plumbing' is"
            ' the median (min..max) of the paired differences, damper_node minus the bare'
            ' plumbing run next to it.'
        ),
        (
            "the input_stamp:=receipt row times each sample by its receipt: damper_node's figure"
            ' less it is the cost of the default sample clock (`input_stamp: clock`,'
            ' core/stamps.py).'
        ),
        (
            "the no-model peer (`python -m benchmarks.peers no-model`) splits damper_node's figure"
            " into the model's stepping (damper_node minus it) and the node's own input checks,"
            ' tick logic and publishing (it minus the bare plumbing).'
        ),
        (
            "the bare plumbing's subscription has damper_node's default QoS (reliable, depth "
            f'{NodeSettings().input_depth}).'
        ),
    ]
    for (kind, executor), runs in results.items():
        bare = results.get(('bare3', executor))
        if kind == 'damper' and bare:
            above = statistics.median([r[0] - b[0] for r, b in zip(runs, bare)])
            table.target(
                f'{executor}: damper_node at most 5 points of one core above the bare plumbing',
                f'{above:+.1f}',
                above <= 5.0,
            )
    return table


def bench_node_callbacks(quick: bool) -> Table:
    """Time the node's Python per sample and tick in-process (no DDS), beside the bare plumbing."""
    from damper_ros.ros.node import DamperNode  # noqa: PLC0415
    import rclpy  # noqa: PLC0415
    from rclpy.parameter import Parameter  # noqa: PLC0415
    from rclpy.time import Time  # noqa: PLC0415
    from std_msgs.msg import Float64  # noqa: PLC0415

    from .peers import BareNode  # noqa: PLC0415

    n, reps = (2000, 3) if quick else (10_000, 5)
    case = CASES[2]
    msgs = [Float64(data=case.u_m(k * 1e-3)) for k in range(n)]
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    table = Table(
        'Node callbacks in-process: one 1 kHz sample and one tick (10 steps + F_d + 3 publishes)',
        ['callbacks', 'per sample + tick [us]', 'at 1 kHz [% of one core]'],
    )
    try:
        sim = [Parameter('use_sim_time', value=True)]
        node = DamperNode(context=ctx, parameter_overrides=sim)
        node_py = DamperNode('damper_node_py', context=ctx, parameter_overrides=sim)
        node_py.stepper = LiveStepper(
            node_py.stepper.params, node_py.stepper.settings, backend='python'
        )
        bare = BareNode(1000.0, 'events', context=ctx, parameter_overrides=sim)
        clocks = {x: x.get_clock() for x in (node, node_py, bare)}
        for c in clocks.values():
            # private: rclpy sets this only when /clock arrives; the benchmark drives time itself
            c._set_ros_time_is_active(True)
        clock = clocks[node]
        t_ns = 10**12

        def run(owner, on_sample, on_tick) -> float:
            """Return the microseconds per sample and tick of ``owner``, on its own sim clock."""
            nonlocal t_ns
            own_clock = clocks[owner]
            spent = 0.0
            for k, m in enumerate(msgs):
                t_ns += 1_000_000
                own_clock.set_ros_time_override(Time(nanoseconds=t_ns))
                info = {  # what the reader takes with a message
                    'source_timestamp': t_ns,
                    'received_timestamp': t_ns,
                    'publication_sequence_number': k + 1,
                    'reception_sequence_number': None,
                }
                t0 = time.perf_counter()
                on_sample(m, info)
                on_tick()
                spent += time.perf_counter() - t0
            return spent / n * 1e6

        def per_call(read: Callable[[], object]) -> float:
            """Return the microseconds per call of a clock read."""
            t0 = time.perf_counter()
            for _ in range(n):
                read()
            return (time.perf_counter() - t0) / n * 1e6

        def python_loops() -> float:
            return run(node_py, node_py._on_message, node_py._on_tick)

        kernel = 'C kernel' if compiled_available() else 'C kernel NOT BUILT: Python loops'
        own = f'damper_node: _on_message + _on_tick ({kernel})'
        rows = {
            own: [],
            'damper_node: _on_message + _on_tick (its Python loops)': [],
            'bare plumbing: _on_sample + _on_tick': [],
            'clock read: node.now_ns() with sim time (rcl handle)': [],
            'clock read: Clock.now().nanoseconds': [],
            'clock read: node.now_ns() without sim time (time.time_ns())': [],
        }
        for _ in range(reps):  # interleaved
            rows[own].append(run(node, node._on_message, node._on_tick))
            rows['damper_node: _on_message + _on_tick (its Python loops)'].append(
                python_loops()
            )
            rows['bare plumbing: _on_sample + _on_tick'].append(
                run(bare, lambda m, info: bare._on_sample(m), bare._on_tick)
            )
            rows['clock read: node.now_ns() with sim time (rcl handle)'].append(
                per_call(node.now_ns)
            )
            rows['clock read: Clock.now().nanoseconds'].append(
                per_call(lambda: clock.now().nanoseconds)
            )
            rows['clock read: node.now_ns() without sim time (time.time_ns())'].append(
                per_call(time.time_ns)
            )
        for stepped in (node, node_py):  # both did step: 10 steps per tick
            assert stepped.stepper.counters.steps >= 10 * (n - 1) * reps
        for label, vals in rows.items():
            per_khz = [v / 10.0 for v in vals] if not label.startswith('clock') else None
            table.rows.append(
                [label, spread_text(vals), spread_text(per_khz, '{:.2f}') if per_khz else '-']
            )
        node.destroy_node()
        node_py.destroy_node()
        bare.destroy_node()
    finally:
        ctx.try_shutdown()
    table.notes += [
        (
            f'{reps} interleaved repetitions of {n} samples and ticks of Case 2 (sim time set'
            ' directly); the time is that of the callbacks alone, timed around them.'
        ),
        (
            "the first row minus the bare plumbing's is what the node adds in its callbacks; the"
            " second runs the model's Python loops instead of the C kernel (as where no compiler"
            ' was at hand); the CPU table above adds the executor, DDS and the process as a whole.'
        ),
    ]
    return table


#: The rig of :func:`bench_stream_policy`: its sampling jitter, its least transport delay,
#: the mean of the delay above that (exponential), and its share of samples 2 ms late, as
#: the HIL table's 1 kHz rows show a rig on this machine (ns, ns, ns, share).
RIG_JITTER_NS, RIG_LINK_NS, RIG_DELAY_NS, RIG_LATE = 30_000, 20_000, 30_000, 0.01


def bench_stream_policy(quick: bool) -> Table:
    """Time the stream policy per sample and tick by ``input_stamp``, ROS-free, a rig's stamps."""
    from damper_ros.core.params import ModelParams  # noqa: PLC0415

    n, reps = (2000, 3) if quick else (5000, 5)
    case, ms, t0 = CASES[2], 1_000_000, 10**18  # stamps near today's epoch, as a rig's
    u = [case.u_m(k * 1e-3) for k in range(n)]
    rng = np.random.default_rng(1)
    source = t0 + np.arange(n) * ms + rng.integers(0, RIG_JITTER_NS, n)
    receipt = (source + RIG_LINK_NS + rng.exponential(RIG_DELAY_NS, n).astype(np.int64)
               + np.where(rng.random(n) < RIG_LATE, 2 * ms, 0))
    stamps = [(int(s), int(r)) for s, r in zip(source, receipt)]

    def per_tick(mode: str) -> float:
        best = float('inf')
        for _ in range(reps):
            st = LiveStepper(ModelParams(), NodeSettings(input_stamp=mode))
            t = time.perf_counter()
            for k, (s, r) in enumerate(stamps):
                st.on_message(u[k], r, s, k + 1, now_ns=r)
                st.on_tick(r + ms // 4)
            best = min(best, (time.perf_counter() - t) / n * 1e6)
            assert st.counters.accepted >= n - 1, st.counters
        return best

    table = Table(
        'The stream policy in-process (no ROS) by input_stamp: one 1 kHz sample of a rig and '
        'one tick (10 steps)',
        ['input_stamp', 'per sample + tick [us]', 'x receipt'],
    )
    figures = {mode: per_tick(mode) for mode in ('receipt', 'source', 'clock')}
    for mode, us in figures.items():
        table.rows.append([mode, f'{us:.1f}', f"{us / figures['receipt']:.2f}"])
    table.notes += [
        f'the best of {reps} runs of {n} samples of Case 2 through LiveStepper.on_message and '
        "on_tick (C kernel when built); the stamps are a rig's: source stamps "
        f'{RIG_JITTER_NS * 1e-3:.0f} us of sampling jitter, receipts '
        f'{RIG_LINK_NS * 1e-3:.0f} us plus an exponential {RIG_DELAY_NS * 1e-3:.0f} us after '
        f'them, {RIG_LATE:.0%} of the samples 2 ms late.',
        "clock (the default for Float64) recovers the rig's sample clock from these stamps "
        '(core/stamps.py); the node callbacks table above runs with sim time, where the '
        'samples are timed by their receipts.',
    ]
    return table


#: A gap between two passes of the latency probe's loop beyond which the probe's own process
#: counts as descheduled during that probe (ns).
