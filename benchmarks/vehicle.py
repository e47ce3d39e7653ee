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


"""N dampers in one node: its CPU at 1 kHz for N = 1, 4, 16 against one damper (``vehicle``)."""

from __future__ import annotations

import statistics
import time

from .processes import Probe, start_process, stop_process
from .report import spread_text, Table

#: The vehicle sizes measured: one damper, a car, a 16-damper rig (e.g. four cars).
SIZES = (1, 4, 16)


def _joints(n: int) -> list[str]:
    return [f'j{k}' for k in range(n)]


def _node_command(kind: str, n: int) -> list[str]:
    """
    Return the node under test: the single damper (``one``) or ``n`` joints' (``joint_names``).

    ``e10``: the energies with every 10th force (energy_every 10), which splits the node's
    cost into its publishing and the rest.
    """
    common = ['damper_ros.ros.entry', '--ros-args', '-p', 'input_type:=joint_state',
              '-p', 'executor:=events']
    if kind == 'one':
        return common + ['-p', 'joint_name:=j0']
    extra = ['-p', 'energy_every:=10'] if kind == 'e10' else []
    return common + ['-p', f"joint_names:=[{','.join(_joints(n))}]"] + extra


def _publish_us() -> tuple[float, float]:
    """
    Return the microseconds of one Float64 publish, median: a message object, its bytes.

    The node publishes the bytes (:func:`damper_ros.core.cdr.float64_bytes`); the message
    object is what a plain rclpy node publishes.
    """
    import rclpy  # noqa: PLC0415
    from std_msgs.msg import Float64  # noqa: PLC0415

    from damper_ros.core.cdr import float64_bytes  # noqa: PLC0415

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node('damper_bench_publish', context=ctx)
        pubs = [node.create_publisher(Float64, f'bench_publish_{k}', 10) for k in range(12)]
        msg, n = Float64(data=1.0), 1000
        runs: dict[bool, list[float]] = {False: [], True: []}
        for _ in range(5):
            for raw in (False, True):
                t = time.perf_counter()
                for k in range(n):
                    for pub in pubs:
                        pub.publish(float64_bytes(k) if raw else msg)
                runs[raw].append((time.perf_counter() - t) / (n * len(pubs)) * 1e6)
        node.destroy_node()
        return statistics.median(runs[False]), statistics.median(runs[True])
    finally:
        ctx.try_shutdown()


def _rig_command(n: int, seconds: float) -> list[str]:
    return ['damper_ros.ros.rig', '--type', 'joint_state', '--joint', ','.join(_joints(n)),
            '--case', '2', '--rate', '1000', '--duration', str(seconds), '--wait-for', '']


def bench_vehicle_stream(quick: bool) -> Table:
    """Time the stream policy's Python per sample and tick, ROS-free: N dampers against one."""
    from damper_ros.core.cases import CASES  # noqa: PLC0415
    from damper_ros.core.multistream import MultiStepper  # noqa: PLC0415
    from damper_ros.core.params import ModelParams, NodeSettings  # noqa: PLC0415
    from damper_ros.core.stream import LiveStepper  # noqa: PLC0415

    n, reps = (1000, 3) if quick else (3000, 5)
    t0_ns, ms = 10**12, 1_000_000
    table = Table(
        'N dampers behind one JointState, in-process (no ROS): one 1 kHz sample and one tick '
        '(10 steps each) through the stream policy',
        ['stepper', 'dampers', 'per sample + tick [us]', 'x the single damper'],
    )

    def per_tick(make, joints: list[str]) -> float:
        u = [CASES[2].u_m(k * 1e-3) for k in range(n)]
        names = ['other'] + joints
        best = float('inf')
        for _ in range(reps):
            st = make()
            t = time.perf_counter()
            for k in range(n):
                st.on_joint_state(names, [0.0] + [u[k]] * len(joints), t0_ns + k * ms,
                                  t0_ns + k * ms + ms // 4, None, k + 1, layout=1)
                st.on_tick(t0_ns + (k + 1) * ms)
            best = min(best, (time.perf_counter() - t) / n * 1e6)
        return best

    settings = NodeSettings(input_type='joint_state')
    one = per_tick(lambda: LiveStepper(ModelParams(), NodeSettings(input_type='joint_state',
                                                                   joint_name='j0')), ['j0'])
    table.rows.append(['LiveStepper (joint_name)', '1', f'{one:.1f}', '1'])
    for size in SIZES:
        joints = _joints(size)
        us = per_tick(lambda: MultiStepper([ModelParams()] * size, settings, joints), joints)
        table.rows.append(['MultiStepper (joint_names)', str(size), f'{us:.1f}',
                           f'{us / one:.2f}'])
    table.notes.append(f'the best of {reps} runs of {n} samples of Case 2 (every joint the '
                       'same signal), each arriving 0.25 ms after its stamp; the callbacks of '
                       'the node and its publishing are not in these figures.')
    return table


def bench_vehicle(quick: bool, env: dict) -> Table:
    """Node CPU with N dampers behind one 1 kHz JointState, interleaved with one damper's."""
    window = 2.0 if quick else 5.0
    reps = 1 if quick else 5
    table = Table(
        'N dampers in one node (joint_names) at publish_rate 1000 Hz, one 1 kHz JointState of '
        f'N joints, events executor; {window:g} s windows',
        ['node', 'dampers', 'CPU [% of one core]', 'x the one-damper node',
         'forces/s of the first joint'],
    )
    runs: dict[tuple[str, int], list[tuple[float, float]]] = {}
    kinds = [('one', 1)] + [('joints', n) for n in SIZES] + [('e10', n) for n in SIZES[1:]]
    for rep in range(reps):
        for kind, n in kinds:  # interleaved: the machine's drift hits every size alike
            probe = Probe(topic='force' if kind == 'one' else 'j0/force')
            proc = start_process(_node_command(kind, n), env)
            rig = start_process(_rig_command(n, window + 6), env)
            try:
                cpu = probe.cpu_of(proc.pid, window, f'the {n}-damper node', timeout=30.0)
                runs.setdefault((kind, n), []).append((cpu, len(probe.arrivals) / window))
            finally:
                stop_process(rig)
                stop_process(proc)
                probe.close()
    one = [cpu for cpu, _ in runs[('one', 1)]]
    names = {'one': 'damper_node, joint_name (the single damper; the peer)',
             'joints': 'damper_node, joint_names',
             'e10': 'damper_node, joint_names, energy_every:=10 (energies at 100 Hz)'}
    ratios = {}
    for (kind, n), rows in runs.items():
        cpus = [cpu for cpu, _ in rows]
        ratio = [c / o for c, o in zip(cpus, one)]
        ratios[(kind, n)] = ratio
        table.rows.append([names[kind], str(n), spread_text(cpus, '{:.1f}'),
                           spread_text(ratio, '{:.2f}') if kind != 'one' else '1',
                           spread_text([r for _, r in rows], '{:.0f}')])
    table.notes += [
        'CPU from /proc/<pid>/stat (user + system) over the window; the rig (one JointState '
        'of N joints at 1 kHz, Case 2 on each) and the listener are separate processes.',
        f'{reps} interleaved repetitions; the ratio is each run over the one-damper run of the '
        'same repetition, median (min..max); the target is judged on the worst repetition.',
        'each damper publishes its <joint>/force and both energies every tick (energy_every 1, '
        "the default): 3 N messages a tick against the one damper's 3.  One std_msgs/Float64 "
        'publish costs {:.1f} us in rclpy and the rmw as the node makes it, from its serialized '
        'bytes, and {:.1f} us from a message object (measured in this run, no subscriber; at 1 '
        "kHz each topic is that many tenths of a point of one core), so the N dampers' "
        'topics, more than their model, set the ratio; the energy_every:=10 rows show '
        'it.'.format(*reversed(_publish_us())),
        'forces/s is what the listener (this process, on the same 2 cores as the node and the '
        'rig) received of j0/force: below 1000 the node or the listener fell behind.',
    ]
    for n, limit in ((4, 1.3), (16, 2.0)):
        worst = max(ratios[('joints', n)])
        table.target(f'{n} dampers in one node at most {limit:g}x the CPU of one damper '
                     '(worst repetition)', f'{worst:.2f}x', worst <= limit)
    median = statistics.median(ratios[('joints', 4)])
    table.notes.append(f'four damper_node processes (the peer without joint_names) cost 4x '
                       f'one by construction; one node of four: {median:.2f}x (median).')
    return table
