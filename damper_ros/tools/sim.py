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
``damper_sim``: simulate the sub-piston damper of Watanabe & Yoshikawa (2024) offline, no ROS.

Examples::

    damper_sim --case 2 --out case2.csv --plot case2.png
    damper_sim --input rig.csv --params config/damper.yaml --out out.csv
    damper_sim --input run.mcap --topic /rig/displacement --out-bag run_force
    python -m damper_ros.tools.sim --case 3 --set r_u=0.001 --set r_l=0.001

Exit status 0 on success, 2 on bad input (one line on stderr naming the file,
row or parameter; no traceback and no partial output file).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import itertools
import math
import sys
import time
from typing import Any, NamedTuple, Optional, Sequence

import numpy as np

from .bags import BagStream, BagWriter, CHUNK_MESSAGES, is_bag
from .common import (
    add_node_argument, atomic, entry_point, InputError, load_values, parse_set, save_figure,
    summary,
)
from ..core.cases import CASES
from ..core.files import input_problem
from ..core.params import ModelParams, NodeSettings, SPECS
from ..core.simulate import (
    COLUMNS, Run, run_function, SampleReplay, Summary, SummaryAccumulator,
)

__all__ = ['main', 'read_input_csv', 'write_plot']


# ---------------------------------------------------------------------------
# Input and output files
# ---------------------------------------------------------------------------


def read_input_csv(path: str) -> tuple[np.ndarray, np.ndarray]:
    """
    Read a recorded displacement: a CSV with a header holding columns ``t`` (s) and ``u_m`` (m).

    Raises :class:`InputError` naming the file and row for a missing file or
    column, an unparsable or non-finite value, or a time that does not increase.
    """
    problem = input_problem(path)
    if problem:
        raise InputError(f'{path}: cannot read input CSV: {problem}')
    try:
        fh = open(path, newline='', encoding='utf-8')
    except OSError as exc:
        raise InputError(f'{path}: cannot read input CSV: {exc.strerror}') from None
    with fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        if header is None:
            raise InputError(f'{path}: empty file; expected a header with columns t,u_m')
        header = [h.strip() for h in header]
        missing = [c for c in ('t', 'u_m') if c not in header]
        if missing:
            raise InputError(
                f"{path}: missing column {', '.join(missing)} in header "
                f"{','.join(header)!r}; expected columns t,u_m"
            )
        it, iu = header.index('t'), header.index('u_m')
        ts: list[float] = []
        us: list[float] = []
        for row_no, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            try:
                t, u = float(row[it]), float(row[iu])
            except (ValueError, IndexError):
                raise InputError(
                    f'{path}: row {row_no}: expected numbers in columns t,u_m, '
                    f'got {",".join(row)!r}'
                ) from None
            if not (math.isfinite(t) and math.isfinite(u)):
                raise InputError(
                    f'{path}: row {row_no}: non-finite value (t={row[it]!r}, '
                    f'u_m={row[iu]!r}); expected finite numbers'
                )
            if ts and t <= ts[-1]:
                raise InputError(
                    f'{path}: row {row_no}: time t={t!r} s does not increase '
                    f'(previous row has t={ts[-1]!r} s)'
                )
            ts.append(t)
            us.append(u)
    if len(ts) < 2:
        raise InputError(f'{path}: need at least 2 samples, found {len(ts)}')
    return np.array(ts), np.array(us)


#: ``--out``'s format of a run's columns: every digit of the doubles, the projection codes as
#: ints (written part by part by :class:`_Outputs`).
_CSV_FORMAT = ['%.17g'] * (len(COLUMNS) - 2) + ['%d', '%d']


def write_plot(run, path: str, title: str) -> None:
    """
    Plot F_d against t and v_m, the energies and the gaps against t (Figures 8-11).

    ``run``: a :class:`Run` or a mapping of its columns ``t, v_m, F_d, E_u, E_l, t_u, t_l``.
    """
    import matplotlib  # noqa: PLC0415 - plots are optional

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt  # noqa: PLC0415

    with atomic(path) as tmp:
        fig, ax = plt.subplots(2, 2, figsize=(11, 7.5), constrained_layout=True)
        t = run['t']
        ax[0, 0].plot(t, run['F_d'], lw=1)
        ax[0, 0].set(xlabel='t [s]', ylabel='F_d [N]', title='damper force against time')
        ax[0, 1].plot(run['v_m'], run['F_d'], lw=1)
        ax[0, 1].set(
            xlabel='v_m = du_m/dt [m/s]', ylabel='F_d [N]', title='damper force against velocity'
        )
        ax[1, 0].plot(t, run['E_u'], lw=1, label='E_u (upper)')
        ax[1, 0].plot(t, run['E_l'], lw=1, label='E_l (lower)', ls='--')
        ax[1, 0].set(xlabel='t [s]', ylabel='E [J]', title='sub-piston energies (3.5)')
        ax[1, 0].legend()
        ax[1, 1].plot(t, run['t_u'] * 1e3, lw=1, label='t_u (upper)')
        ax[1, 1].plot(t, run['t_l'] * 1e3, lw=1, label='t_l (lower)')
        ax[1, 1].set(xlabel='t [s]', ylabel='gap [mm]', title='channel gaps (2.12)')
        ax[1, 1].legend()
        for a in ax.flat:
            a.grid(True, alpha=0.3)
        save_figure(fig, tmp, title)


# ---------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------


class _Progress:
    """A progress bar on stderr, shown once a run has taken more than a couple of seconds."""

    def __init__(self, enabled: bool, after_s: float = 2.0) -> None:
        self.enabled = enabled
        self.start = time.monotonic()
        self.after = after_s
        self.shown = False

    def __call__(self, fraction: float) -> None:
        if not self.enabled or time.monotonic() - self.start < self.after:
            return
        self.shown = True
        filled = int(40 * fraction)
        sys.stderr.write(f"\r[{'#' * filled}{'.' * (40 - filled)}] {100 * fraction:5.1f} %")
        sys.stderr.flush()

    def close(self) -> None:
        if self.shown:
            sys.stderr.write(f"\r[{'#' * 40}] 100.0 %\n")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog='damper_sim',
        description=summary(__doc__),
    )
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument('--case', type=int, metavar='N',
                     help="the paper's Section 4 case: 1, 2 or 3 (this or --input)")
    src.add_argument(
        '--input',
        metavar='FILE',
        help='replay a recorded displacement: a CSV (columns t in s, u_m in m) or a rosbag2 '
        'bag (a .mcap or .db3 file, or a bag folder; see --topic)',
    )
    ap.add_argument('--topic', default='/displacement',
                    help='with a bag: the topic, std_msgs/Float64 (timed by its recorded time) or '
                    'sensor_msgs/JointState (timed by header.stamp); default %(default)s')
    ap.add_argument('--joint', default='',
                    help="with a JointState topic: the joint (default '': the only one)")
    ap.add_argument('--out-bag', metavar='DIR',
                    help='with a bag: write force, energy/upper and energy/lower '
                    '(std_msgs/Float64) at publish_rate as a new bag folder, in the storage '
                    'format of the input (default: none)')
    ap.add_argument(
        '--params',
        metavar='FILE.yaml',
        default=None,
        help="ROS 2 parameter file (default: the package's config/damper.yaml)",
    )
    add_node_argument(ap)
    ap.add_argument('--dt', type=float, default=None, metavar='S',
                    help="time step in s (default: the parameter file's dt)")
    ap.add_argument(
        '--set',
        action='append',
        default=[],
        metavar='NAME=VALUE',
        help='override one parameter (repeatable; SI units), e.g. --set rho=835.0 '
        '(default: none)',
    )
    ap.add_argument(
        '--grid',
        action='append',
        default=[],
        metavar='NAME=V1,V2,...',
        help=(
            'run the grid of all combinations of these values (repeatable) in lockstep; '
            '--out then writes one summary row per parameter set (needs --case; default: none)'
        ),
    )
    ap.add_argument(
        '--every',
        type=int,
        default=10,
        metavar='K',
        help='with --grid: evaluate F_d every K steps (default %(default)s: 1 kHz at dt = 1e-4)',
    )
    ap.add_argument('--out', metavar='OUT.csv',
                    help='write every step (default: none, the summary only): '
                    + ','.join(COLUMNS))
    ap.add_argument('--plot', metavar='OUT.png',
                    help='write F_d(t), F_d(v_m), energies and gaps (default: none)')
    ap.add_argument(
        '--live',
        action='store_true',
        help="with --input: apply the node's live rules of the parameter file (gates, stale hold, "
        're-anchor, drop; ticks at publish_rate in timer mode), as damper_node would',
    )
    ap.add_argument('--quiet', action='store_true', help='no summary and no progress bar')
    return ap


def _format_summary(s: Summary, params: ModelParams, label: str, elapsed: float) -> str:
    side_name = {'u': 'upper', 'l': 'lower'}
    lines = [
        f'damper_sim: {label}',
        f'  steps: {s.steps} of dt = {params.dt_ns * 1e-9:g} s in {elapsed:.2f} s wall',
        f'  F_d range: [{s.F_min:.6g}, {s.F_max:.6g}] N',
        f"  max energy: E_u = {s.E_max['u']:.6g} J, E_l = {s.E_max['l']:.6g} J",
    ]
    for (side, label_b), count in s.proj_counts.items():
        first = s.proj_first_t[(side, label_b)]
        when = f', first at t = {first:.4f} s' if first is not None else ''
        lines.append(f'  projections, {side_name[side]} gap held {label_b}: {count} steps{when}')
    for side in ('u', 'l'):
        lines.append(
            f'  max |energy residual| before the first {side_name[side]} projection: '
            f'{s.max_res_before_proj[side]:.3g} J'
        )
    lines.append(f'  hydraulic lock (both channels closed): {s.lock_steps} steps')
    return '\n'.join(lines)


def _parse_grid(items: Sequence[str]) -> dict[str, list]:
    grid: dict[str, list] = {}
    for item in items:
        name, sep, text = item.partition('=')
        name = name.strip()
        if not sep or not text.strip():
            raise InputError(f'--grid {item!r}: expected NAME=V1,V2,...')
        if name not in SPECS:
            raise InputError(f"--grid {item!r}: unknown parameter '{name}'")
        values = []
        for part in text.split(','):
            one = parse_set([f'{name}={part.strip()}'])
            values.append(one[name])
        grid[name] = values
    return grid


def _run_grid_cli(args, values: dict, path: str, case, label: str) -> int:
    from ..core.simulate import GRID_COLUMNS, run_grid  # noqa: PLC0415

    grid = _parse_grid(args.grid)
    if args.every < 1:
        raise InputError(f'--every {args.every}: expected a whole number >= 1')
    names = list(grid)
    combos = list(itertools.product(*grid.values()))
    params = []
    for combo in combos:
        try:
            params.append(ModelParams.from_mapping({**values, **dict(zip(names, combo))}))
        except ValueError as exc:
            raise InputError(f'--grid combination {dict(zip(names, combo))}: {exc}') from None
    progress = _Progress(enabled=not args.quiet and sys.stderr.isatty())
    start = time.monotonic()
    run = run_grid(params, case.u_m, case.v_m, case.T, every=args.every, progress=progress)
    progress.close()
    elapsed = time.monotonic() - start
    if args.out:
        with atomic(args.out) as tmp:
            cols = [np.array([c[i] for c in combos], dtype=float) for i in range(len(names))]
            cols += [run.summary[k].astype(float) for k in GRID_COLUMNS]
            fmt = ['%.17g'] * len(names) + ['%.17g'] * 4 + ['%d'] * 5 + ['%.3g']
            np.savetxt(
                tmp,
                np.column_stack(cols),
                delimiter=',',
                header=','.join(names + list(GRID_COLUMNS)),
                comments='',
                fmt=fmt,
            )
    if args.plot:
        _write_grid_plot(run, names, combos, args.plot, label)
    if not args.quiet:
        print(
            f"damper_sim: {label}; grid of {len(combos)} parameter sets ({' x '.join(names)}) "
            f'in {elapsed:.2f} s wall, F_d every {args.every} steps'
        )
        for combo, i in zip(combos, range(len(combos))):
            desc = ', '.join(f'{n}={v!r}' for n, v in zip(names, combo))
            s = run.summary
            print(
                f"  {desc}: F_d in [{s['F_min'][i]:.6g}, {s['F_max'][i]:.6g}] N, projections u"
                f" {s['proj_u_closed'][i]}/{s['proj_u_open'][i]}, l"
                f" {s['proj_l_closed'][i]}/{s['proj_l_open'][i]} (closed/open), lock"
                f" {s['lock_steps'][i]}"
            )
        for what, where in (('csv', args.out), ('plot', args.plot)):
            if where:
                print(f'  wrote {what}: {where}')
    return 0


def _write_grid_plot(run, names, combos, path: str, title: str) -> None:
    import matplotlib  # noqa: PLC0415

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt  # noqa: PLC0415

    with atomic(path) as tmp:
        fig, ax = plt.subplots(1, 2, figsize=(12, 4.8), constrained_layout=True)
        for i, combo in enumerate(combos[:12]):
            lab = ', '.join(f'{n}={v:g}' for n, v in zip(names, combo))
            ax[0].plot(run.t, run.F[:, i], lw=1, label=lab)
            ax[1].plot(run.v_m, run.F[:, i], lw=1, label=lab)
        ax[0].set(xlabel='t [s]', ylabel='F_d [N]', title='damper force against time')
        ax[1].set(xlabel='v_m [m/s]', ylabel='F_d [N]', title='damper force against velocity')
        for a in ax:
            a.grid(True, alpha=0.3)
        ax[1].legend(fontsize=7)
        more = f' (first 12 of {len(combos)})' if len(combos) > 12 else ''
        save_figure(fig, tmp, title + more)


class _Input(NamedTuple):
    """What a run is fed: a case, samples of a CSV, or a bag (read as the run goes), its label."""

    case: Any
    ts: Any
    us: Any
    bag: Any
    label: str


def _input(args: argparse.Namespace, values: dict) -> _Input:
    """Return the run's input from ``--case`` or ``--input`` (a case sets its initial values)."""
    if args.case is not None:
        if args.case not in CASES:
            raise InputError(
                f'--case {args.case}: unknown case; expected one of {", ".join(map(str, CASES))}'
            )
        case = CASES[args.case]
        values.update(case.initial)
        return _Input(case, None, None, None,
                      f'Case {case.number}, {case.title}, T = {case.T:g} s')
    if is_bag(args.input):
        return _Input(None, None, None, BagStream(args.input, args.topic, args.joint), '')
    ts, us = read_input_csv(args.input)
    return _Input(None, ts, us, None,
                  f'replay of {args.input} ({len(ts)} samples, {ts[-1] - ts[0]:g} s)')


#: The most rows ``--plot`` keeps: every s-th step, s doubling as the run grows, so a
#: replay of any length plots in bounded memory; 2^17 points are over 100 per pixel
#: column of the figure.  The summary's figures use every step.
MAX_PLOT_ROWS = 2 ** 17
_PLOT_COLUMNS = ('t', 'v_m', 'F_d', 'E_u', 'E_l', 't_u', 't_l')


class _PlotRows:
    """The rows of a run kept for ``--plot``: every ``stride``-th step, at most MAX_PLOT_ROWS."""

    def __init__(self) -> None:
        self.stride = 1
        self.seen = 0
        self.cols: dict[str, list] = {c: [] for c in _PLOT_COLUMNS}

    def add(self, part: Run) -> None:
        first = (-self.seen) % self.stride  # the first row of this part on the stride
        for c in _PLOT_COLUMNS:
            self.cols[c].append(part[c][first::self.stride])
        self.seen += len(part)
        while sum(len(a) for a in self.cols['t']) > MAX_PLOT_ROWS:
            self.stride *= 2
            for c in _PLOT_COLUMNS:  # kept rows are at multiples of the old stride
                self.cols[c] = [np.concatenate(self.cols[c])[::2]]

    def mapping(self) -> dict[str, np.ndarray]:
        return {c: np.concatenate(v) for c, v in self.cols.items()}


class _Outputs:
    """
    ``--out``, ``--plot`` and ``--out-bag`` written as the run goes, and the summary's figures.

    Each part of a run (:class:`damper_ros.core.simulate.SampleReplay`) is appended to the
    CSV and the bag at once, so memory does not grow with the recording.  The bag holds
    every k-th step, k the steps per ``publish_rate`` tick (the node's output rate), at the
    input bag's own times.  Every file appears whole at the end or not at all.
    """

    def __init__(self, args: argparse.Namespace, values: dict, params: ModelParams,
                 source: Optional[BagStream] = None) -> None:
        self.args = args
        self.summary = SummaryAccumulator()
        self.plot = _PlotRows() if args.plot else None
        self.stack = contextlib.ExitStack()
        self.csv = None
        self.bag = None
        self.rows = 0
        self.every = max(1, round(NodeSettings.from_mapping(values).tick_ns / params.dt_ns))
        self.source = source  # the input bag: its storage, its first sample's time (t0)

    def __enter__(self) -> '_Outputs':
        with contextlib.ExitStack() as stack:
            if self.args.out:
                tmp = stack.enter_context(atomic(self.args.out))
                self.csv = stack.enter_context(open(tmp, 'w'))
                self.csv.write(','.join(COLUMNS) + '\n')
            if self.args.out_bag:
                self.bag = stack.enter_context(BagWriter(
                    self.args.out_bag, self.source.storage,
                    ('/force', '/energy/upper', '/energy/lower')))
            self.stack = stack.pop_all()
        return self

    def add(self, part: Run) -> None:
        """Append the rows of ``part``."""
        self.summary.add(part)
        if self.plot is not None:
            self.plot.add(part)
        if self.csv is not None and len(part):
            arr = np.column_stack([part[c] for c in COLUMNS])
            np.savetxt(self.csv, arr, delimiter=',', fmt=_CSV_FORMAT)
        if self.bag is not None:
            rows = slice((-self.rows) % self.every, len(part), self.every)
            t0 = self.source.t0_ns  # read with the first sample, before any row is made
            t_out = t0 + np.round(part['t'][rows] * 1e9).astype(np.int64)  # ns, exact
            self.bag.write(t_out, {'/force': part['F_d'][rows],
                                   '/energy/upper': part['E_u'][rows],
                                   '/energy/lower': part['E_l'][rows]})
        self.rows += len(part)

    def __exit__(self, *exc) -> Optional[bool]:
        return self.stack.__exit__(*exc)


def _samples(feed: _Input, chunk: int):
    """Yield the samples of a CSV input in parts of ``chunk``, as (int ns, m) arrays."""
    t_ns = np.array([round(float(x) * 1e9) for x in feed.ts], dtype=np.int64)
    for i in range(0, len(t_ns), chunk):
        yield t_ns[i:i + chunk], feed.us[i:i + chunk]


def _replay(args, values: dict, params: ModelParams, feed: _Input, progress) -> tuple:
    """Replay samples of a CSV or a bag part by part into the outputs; return (summary, label)."""
    source = feed.bag if feed.bag is not None else contextlib.nullcontext()
    with source:
        total = feed.bag.count if feed.bag is not None else len(feed.ts)
        parts = feed.bag if feed.bag is not None else _samples(feed, CHUNK_MESSAGES)
        with _Outputs(args, values, params, feed.bag) as out:
            replay = SampleReplay(params, out.add, NodeSettings.from_mapping(values),
                                  live=args.live)
            done = 0
            for t_ns, u in parts:
                replay.feed(t_ns, u)
                done += len(t_ns)
                progress(min(1.0, done / max(total, 1)))
            replay.finish()
            summary = out.summary.result(replay.stepper.damper)
            label = feed.label
            if feed.bag is not None:
                b = feed.bag
                label = (f'replay of {args.input} {b.topic} ({b.msgtype}, {b.read} samples, '
                         f'{(b.last_ns - b.t0_ns) * 1e-9:g} s)')
            if out.plot is not None:
                write_plot(out.plot.mapping(), args.plot, label)
    return summary, label


def run_cli(argv: Optional[Sequence[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    path, values = load_values(args.params, args.set, args.node, 'damper_sim')
    if args.dt is not None:
        values['dt'] = args.dt
    feed = _input(args, values)
    if args.out_bag and feed.bag is None:
        raise InputError('--out-bag: needs a bag as --input')
    if args.grid:
        if feed.case is None:
            raise InputError(
                '--grid: needs --case (a grid runs every parameter set on the same analytic input)'
            )
        return _run_grid_cli(args, values, path, feed.case, feed.label)
    try:
        params = ModelParams.from_mapping(values)
    except ValueError as exc:
        raise InputError(f'{path}: {exc}') from None
    progress = _Progress(enabled=not args.quiet and sys.stderr.isatty())
    start = time.monotonic()
    if feed.case is not None:
        case = feed.case
        run = run_function(params, case.u_m, case.v_m, case.T, progress=progress)
        with _Outputs(args, values, params) as out:
            out.add(run)
            if out.plot is not None:
                write_plot(run, args.plot, feed.label)
        summary, label = out.summary.result(run.damper), feed.label
    else:
        summary, label = _replay(args, values, params, feed, progress)
    progress.close()
    elapsed = time.monotonic() - start
    if not args.quiet:
        print(_format_summary(summary, params, label, elapsed))
        for what, where in (('csv', args.out), ('plot', args.plot), ('bag', args.out_bag)):
            if where:
                print(f'  wrote {what}: {where}')
    return 0


main = entry_point('damper_sim', run_cli)

if __name__ == '__main__':
    sys.exit(main())
