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
``damper_demo``: the node with its default parameters against a built-in rig, live.

Starts two processes that talk over DDS, as a user would run them::

    damper_node --ros-args --params-file config/damper.yaml -p wrench_topic:=force_stamped
    damper_rig --case 2            # publishes the paper's Case 2 displacement at 1 kHz

and listens in-process to ``displacement``, ``force``, ``force_stamped`` (each force with
its model time), ``energy/upper``, ``energy/lower`` and ``/diagnostics``.  Prints a status
line about twice a second, stops after the case's T (or Ctrl-C) and writes a PNG of every
force against its model time and against v_m (the hysteresis loop), over the offline
simulator's run of the same case.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from typing import Optional

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from std_msgs.msg import Float64

from .common import summary
from ..core.cases import CASES
from ..core.paramfile import load_parameter_file
from ..core.params import default_parameter_file, ModelParams, NODE_NAME
from ..core.rigrecord import read_rig_record
from ..core.simulate import run_function

__all__ = ['main']

_LEVEL = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}


class Listener(Node):
    """Records what the node and the rig publish, with receive times."""

    def __init__(self) -> None:
        super().__init__('damper_demo_listener')
        self.u: list[tuple[float, float]] = []
        self.F: list[tuple[float, float]] = []
        self.E_u = self.E_l = float('nan')
        self.level = '-'
        self.create_subscription(
            Float64, 'displacement', lambda m: self.u.append((self._t(), m.data)), 100
        )
        self.create_subscription(
            Float64, 'force', lambda m: self.F.append((self._t(), m.data)), 100
        )
        self.W: list[tuple[int, float]] = []  # (model time ns, F_d N)
        self.create_subscription(WrenchStamped, 'force_stamped', self._on_wrench, 1000)
        self.create_subscription(Float64, 'energy/upper', self._on_eu, 100)
        self.create_subscription(Float64, 'energy/lower', self._on_el, 100)
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)

    def _t(self) -> float:
        return time.monotonic()

    def _on_wrench(self, m: WrenchStamped) -> None:
        stamp = m.header.stamp
        self.W.append((stamp.sec * 1_000_000_000 + stamp.nanosec, -m.wrench.force.z))

    def _on_eu(self, m: Float64) -> None:
        self.E_u = m.data

    def _on_el(self, m: Float64) -> None:
        self.E_l = m.data

    def _on_diag(self, m: DiagnosticArray) -> None:
        for s in m.status:
            if s.hardware_id == 'damper_ros':
                self.level = f"{_LEVEL.get(ord(s.level), '?')}: {s.message}"


def _stop(proc: subprocess.Popen, timeout: float = 5.0) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def _plot(listener: Listener, case_no: int, params: ModelParams, path: str, t0_ns: int,
          duration: float) -> None:
    import matplotlib  # noqa: PLC0415

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt  # noqa: PLC0415

    # each force at the model time it belongs to (WrenchStamped), from the rig's t = 0 (its
    # first sampling instant); v_m there is the case's own (the rig publishes u_m(t))
    t_ns = np.array([w[0] for w in listener.W], dtype=np.int64)
    tF = (t_ns - t0_ns) * 1e-9
    FF = np.array([w[1] for w in listener.W])
    within = tF <= duration  # after the last sample the node holds u_m (stale input)
    tF, FF = tF[within], FF[within]
    case = CASES[case_no]
    ref = run_function(params.replace(**case.initial), case.u_m, case.v_m, case.T)
    fig, ax = plt.subplots(1, 2, figsize=(12, 4.8), constrained_layout=True)
    ax[0].plot(ref['t'], ref['F_d'], lw=2.5, color='0.7', label='damper_sim (offline)')
    ax[0].plot(tF, FF, '.', ms=1.5, label='damper_node (live, over DDS): every force')
    ax[0].set(xlabel='t [s]', ylabel='F_d [N]', title=f'Case {case_no}: damper force against time')
    ax[1].plot(ref['v_m'], ref['F_d'], lw=2.5, color='0.7', label='damper_sim (offline)')
    ax[1].plot([case.v_m(t) for t in tF], FF, '.', ms=1.5, label='damper_node (live)')
    ax[1].set(xlabel='v_m [m/s]', ylabel='F_d [N]', title='hysteresis loop: F_d against v_m')
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend()
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def build_parser() -> argparse.ArgumentParser:
    """Return the command line of ``damper_demo`` (its ``--help``)."""
    ap = argparse.ArgumentParser(prog='damper_demo', description=summary(__doc__))
    ap.add_argument('--case', type=int, default=2, choices=sorted(CASES),
                    help="the paper's input u_m(t) of Section 4 (default %(default)s)")
    ap.add_argument('--params', default=None, metavar='FILE.yaml',
                    help="parameter file (default: the package's config/damper.yaml)")
    ap.add_argument('--duration', type=float, default=None, metavar='S',
                    help="seconds (default: the case's T)")
    ap.add_argument('--rate', type=float, default=1000.0, metavar='HZ',
                    help='rig samples per second (default %(default)s)')
    ap.add_argument('--plot', default='out/damper_demo.png', metavar='OUT.png',
                    help='PNG to write (default %(default)s)')
    return ap


def main(args: Optional[list[str]] = None) -> int:
    argv = sys.argv[1:] if args is None else args
    ap = build_parser()
    opts = ap.parse_args(argv)
    params_file = opts.params or default_parameter_file()
    params = ModelParams.from_mapping(load_parameter_file(params_file, NODE_NAME)[0])
    duration = CASES[opts.case].T if opts.duration is None else opts.duration

    py = sys.executable
    node_proc = subprocess.Popen(
        [py, '-m', 'damper_ros.ros.entry', '--ros-args', '--params-file', params_file,
         '-p', 'wrench_topic:=force_stamped']
    )
    rclpy.init()
    listener = Listener()
    executor = EventsExecutor()  # four 1 kHz subscriptions: the cheaper executor
    executor.add_node(listener)
    rig_proc = None
    status = 0
    record = os.path.join(tempfile.mkdtemp(prefix='damper_demo_'), 'rig.csv')
    try:
        # start the rig once the node is up (its force publisher is visible)
        deadline = time.monotonic() + 20.0
        while rclpy.ok() and not listener.get_publishers_info_by_topic('force'):
            if node_proc.poll() is not None:
                print(
                    f'damper_demo: damper_node exited with status {node_proc.returncode}',
                    file=sys.stderr,
                )
                return 1
            if time.monotonic() > deadline:
                print('damper_demo: damper_node did not come up within 20 s', file=sys.stderr)
                return 1
            executor.spin_once(timeout_sec=0.1)
        rig_proc = subprocess.Popen(
            [
                py,
                '-m',
                'damper_ros.ros.rig',
                '--case',
                str(opts.case),
                '--rate',
                repr(opts.rate),
                '--duration',
                repr(duration),
                '--wait-for',
                'damper_node,damper_demo_listener',
                '--record',
                record,
            ]
        )
        print(
            f'damper_demo: Case {opts.case} for {duration:g} s; watch with '
            "damper_watch (or 'ros2 topic echo /force' in a ROS install)"
        )
        next_line = time.monotonic() + 0.5
        while rclpy.ok() and rig_proc.poll() is None:
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() >= next_line:
                next_line += 0.5
                if listener.u and listener.F:
                    t = listener.F[-1][0] - listener.u[0][0]
                    print(
                        f't = {t:6.2f} s  u_m = {listener.u[-1][1]:+.4f} m  F_d ='
                        f' {listener.F[-1][1]:+9.2f} N  E_u = {listener.E_u:10.3f} J  E_l ='
                        f' {listener.E_l:10.3f} J  [{listener.level}]',
                        flush=True,
                    )
                else:
                    print('waiting for the stream ...', flush=True)
        end = time.monotonic() + 0.2
        while time.monotonic() < end:  # the last forces in flight
            executor.spin_once(timeout_sec=0.02)
    except (KeyboardInterrupt, ExternalShutdownException):
        print('damper_demo: interrupted')
    finally:
        if rig_proc is not None:
            _stop(rig_proc)
        node_status = _stop(node_proc)
        if node_status != 0:
            print(f'damper_demo: damper_node exited with status {node_status}', file=sys.stderr)
            status = 1
        listener.destroy_node()
        rclpy.try_shutdown()
    if len(listener.W) < 10 or len(listener.u) < 10:
        print(
            f'damper_demo: too little data to plot ({len(listener.u)} samples,'
            f' {len(listener.F)} forces)',
            file=sys.stderr,
        )
        return 1
    try:
        t0_ns = int(read_rig_record(record).t_ns[0])  # the rig's first sampling instant
    except (OSError, IndexError, KeyError, ValueError):
        print(f'damper_demo: no record of the rig in {record}', file=sys.stderr)
        return 1
    _plot(listener, opts.case, params, opts.plot, t0_ns, duration)
    F = np.array([x[1] for x in listener.F])
    case = CASES[opts.case]
    ref = run_function(params.replace(**case.initial), case.u_m, case.v_m, duration)
    print(
        f'damper_demo: the listener received {len(listener.u)} samples and {len(F)} forces, F_d in'
        f' [{F.min():.1f}, {F.max():.1f}] N (offline [{ref["F_d"].min():.1f}, '
        f'{ref["F_d"].max():.1f}] N), all finite: {bool(np.isfinite(F).all())}; wrote {opts.plot}'
    )
    return status


if __name__ == '__main__':
    sys.exit(main())
