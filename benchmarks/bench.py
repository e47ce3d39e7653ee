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
``bash scripts/bench.sh``: benchmarks against the peers a user would pick; writes BENCHMARKS.md.

    scripts/bench.sh                 # every section, into BENCHMARKS.md
    scripts/bench.sh --quick         # the same tables on small sizes, into out/bench_quick.md
    scripts/bench.sh --only model    # one section: model, ivp, batch, toolkit, node, hil, faults
    scripts/bench.sh --soak 600      # the soak of RELIABILITY.md (node at 1 kHz, 5 kHz input)

The sections are modules of this package (``SECTIONS``); the report is :mod:`.report` and
the process kit :mod:`.processes`.  Every ratio is measured side by side in one run;
absolute figures on a shared 2-core machine are only indicative.  Each table gives the
median and the spread (min..max) of its repetitions.  Nothing here asserts a speed: the test
suite runs ``--quick --only model`` once as a smoke test.
"""


from __future__ import annotations

import argparse
import datetime
import os
import shlex
import sys
import time
from typing import Callable, Optional

from damper_ros.testing import claim_domain, release_domain

from .batch import bench_batch
from .faults import bench_faults
from .hil import bench_hil, hil_choice, HIL_LOADS, HilChoice
from .ivp import bench_ivp
from .joints import bench_joints
from .latency import bench_node_latency, bench_node_rate
from .model import bench_model
from .node import bench_node_callbacks, bench_node_cpu, bench_stream_policy
from .replay import bench_replay
from .report import machine_info, met_text, Table
from .soak import bench_soak
from .toolkit import bench_toolkit
from .vehicle import bench_vehicle, bench_vehicle_stream

__all__ = ['main', 'SECTIONS']


def _node(quick: bool, env: dict) -> list[Table]:
    return [bench_node_cpu(quick, env), bench_node_callbacks(quick), bench_stream_policy(quick),
            bench_node_latency(quick, env), bench_node_rate(quick, env)]


#: The sections of a run, in order: name -> ``(quick, env) -> tables``.
SECTIONS: dict[str, Callable[[bool, dict], list[Table]]] = {
    'model': lambda quick, env: [bench_model(quick)],
    'ivp': lambda quick, env: [bench_ivp(quick)],
    'batch': lambda quick, env: [bench_batch(quick)],
    'toolkit': lambda quick, env: [bench_toolkit(quick)],
    'replay': lambda quick, env: [bench_replay(quick)],
    'node': _node,
    'hil': lambda quick, env: [bench_hil(quick, env)],
    'faults': lambda quick, env: [bench_faults(quick, env)],
    'joints': lambda quick, env: [bench_joints(quick, env)],
    'vehicle': lambda quick, env: [bench_vehicle_stream(quick), bench_vehicle(quick, env)],
}


def run(quick: bool, only: Optional[list[str]], out: Optional[str],
        hil: Optional[HilChoice] = None) -> str:
    """
    Run the sections (``only``: these, else all) and return the Markdown; write ``out``.

    ``hil``: the rows, machine states and repetitions of the hil section (default: all).
    """
    sections = dict(SECTIONS)
    if hil is not None:
        sections['hil'] = lambda quick, env: [bench_hil(quick, env, hil)]
    started = time.monotonic()
    domain, lock = claim_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    tables: list[Table] = []
    try:
        for section in only or SECTIONS:
            print(f'damper_bench: {section} ...', file=sys.stderr, flush=True)
            tables += sections[section](quick, env)
    finally:
        release_domain(lock)
    cmd = shlex.join(['bash', 'scripts/bench.sh', *sys.argv[1:]])
    head = [
        '# Benchmarks',
        '',
        (
            f"Written by `{cmd}` on {datetime.datetime.now().strftime('%Y-%m-%d %H:%M')} "
            f'in {time.monotonic() - started:.0f} s.'
        ),
        '',
    ]
    head += [f'- {line}' for line in machine_info()]
    head += [
        (
            '- ratios are measured side by side in this run; absolute figures depend on the'
            ' machine and its load.'
        ),
        '',
    ]
    targets = [(t.title, *row) for t in tables for row in t.targets]
    if targets:
        met = sum(ok for *_, ok in targets)
        head += [f'## Targets: {met} of {len(targets)} met', '',
                 '| table | target | measured | met |', '|---|---|---|---|']
        head += [f'| {title} | {t} | {m} | {met_text(ok)} |' for title, t, m, ok in targets]
        head += ['', '## Tables', '']
    text = '\n'.join(head) + '\n' + '\n'.join(t.markdown() for t in tables)
    if out:
        os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
        with open(out, 'w', encoding='utf-8') as fh:
            fh.write(text)
    return text


def default_out(quick: bool, only: Optional[list[str]], partial: bool = False) -> str:
    """
    Where a run writes by default: the tracked BENCHMARKS.md only from a full run.

    ``partial``: some of the hil section's rows, states or another number of repetitions.
    """
    if quick:
        return os.path.join('out', 'bench_quick.md')
    if partial or (only and set(only) != set(SECTIONS)):
        return os.path.join('out', 'bench.md')
    return 'BENCHMARKS.md'


def main(args: Optional[list[str]] = None) -> int:
    ap = argparse.ArgumentParser(
        prog='scripts/bench.sh', description=__doc__.strip().splitlines()[0]
    )
    ap.add_argument('--quick', action='store_true',
                    help='small sizes, one repetition: a smoke run (writes out/bench_quick.md)')
    ap.add_argument(
        '--only', action='append', choices=list(SECTIONS),
        help='run only this section (repeatable; default: every section)'
    )
    ap.add_argument(
        '--soak',
        type=float,
        metavar='SECONDS',
        help='instead: the soak of RELIABILITY.md for SECONDS (exit 1 if a hard check fails)',
    )
    ap.add_argument(
        '--out',
        default=None,
        help=(
            "Markdown file to write ('-': stdout only; default: BENCHMARKS.md for a full run of "
            'every section, out/bench_quick.md with --quick, out/bench.md with --only or --hil-*, '
            'out/soak.md with --soak)'
        ),
    )
    ap.add_argument(
        '--hil-row', action='append', metavar='LABEL',
        help="hil: run only the row of this label (repeatable), e.g. 'clock, input, 100 Hz'"
    )
    ap.add_argument('--hil-load', action='append', choices=HIL_LOADS,
                    help='hil: only this machine state (repeatable; default: both)')
    ap.add_argument('--hil-reps', type=int, metavar='N',
                    help="hil: N repetitions of every row chosen (default: each row's own)")
    opts = ap.parse_args(sys.argv[1:] if args is None else args)
    try:
        hil = hil_choice(opts.hil_row, opts.hil_load, opts.hil_reps)
    except ValueError as exc:
        ap.error(str(exc))
    if opts.soak is not None:
        domain, lock = claim_domain()
        env = dict(
            os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST'
        )
        os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        try:
            table, ok = bench_soak(opts.soak, env)
        finally:
            release_domain(lock)
        cmd = shlex.join(['bash', 'scripts/bench.sh', *(sys.argv[1:] if args is None else args)])
        text = (
            f"Written by `{cmd}` on {datetime.datetime.now().strftime('%Y-%m-%d %H:%M')}.\n\n"
            + '\n'.join(f'- {line}' for line in machine_info())
            + '\n\n'
            + table.markdown()
        )
        out = opts.out or 'out/soak.md'
        if out != '-':
            os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
            with open(out, 'w', encoding='utf-8') as fh:
                fh.write(text)
        print(text)
        if not ok:
            print('damper_bench: soak: a hard check failed (see the table)', file=sys.stderr)
        return 0 if ok else 1
    out = opts.out or default_out(opts.quick, opts.only, hil is not None)
    text = run(opts.quick, opts.only, None if out == '-' else out, hil)
    print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
