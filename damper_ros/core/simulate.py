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
Offline runs of the model: an analytic input or recorded samples, recorded column by column.

No rclpy.  Used by the ``damper_sim`` command, the tests and the benchmarks.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Callable, Optional, Sequence

import numpy as np

from .model import Damper, PROJ_CLOSED, PROJ_OPEN, StepReport
from .params import ModelParams, NodeSettings
from .stream import LiveStepper

__all__ = [
    'COLUMNS',
    'GRID_COLUMNS',
    'Run',
    'GridRun',
    'run_function',
    'PART_ROWS',
    'SampleReplay',
    'concat',
    'run_samples',
    'SummaryAccumulator',
    'run_grid',
    'force_error',
    'Summary',
    'summarize',
]

#: The columns of a run, in the order ``damper_sim --out`` writes them (SI units).
COLUMNS = (
    't',
    'u_m',
    'v_m',
    'u_u',
    'v_u',
    'u_l',
    'v_l',
    't_u',
    't_l',
    'F_d',
    'E_u',
    'E_l',
    'D_u',
    'D_l',
    'W_u',
    'W_l',
    'res_u',
    'res_l',
    'proj_u',
    'proj_l',
)


@dataclass
class Run:
    """A recorded run: one array per column of :data:`COLUMNS`, plus the final stepper."""

    data: dict[str, np.ndarray]
    damper: Damper
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[name]

    def __len__(self) -> int:
        return len(self.data['t'])


def _row(d: Damper, t: float, u_m: float, v_m: float, F: float, pu: int, pl: int) -> tuple:
    lu, ll = d.ledger_u, d.ledger_l
    return (
        t,
        u_m,
        v_m,
        d.U_u,
        d.V_u,
        d.U_l,
        d.V_l,
        d.t_u,
        d.t_l,
        F,
        lu.E,
        ll.E,
        lu.D,
        ll.D,
        lu.W,
        ll.W,
        lu.residual,
        ll.residual,
        pu,
        pl,
    )


def _finish(rows: list, d: Damper, pproj_u: list, pproj_l: list) -> Run:
    arr = np.array(rows, dtype=float).reshape(-1, len(COLUMNS))
    data = {name: arr[:, i] for i, name in enumerate(COLUMNS)}
    return Run(data=data, damper=d, extra={'P_u': np.array(pproj_u), 'P_l': np.array(pproj_l)})


def run_function(
    params: ModelParams,
    u_m: Callable[[float], float],
    v_m: Callable[[float], float],
    T: float,
    progress: Optional[Callable[[float], None]] = None,
) -> Run:
    """
    Run from ``t = 0`` to the last step at or before ``T`` (s) with an analytic input.

    ``f_{n+1/2} = K u_m((n + 1/2) dt)``; ``F_{d,n}`` uses the analytic ``v_m(n dt)``
    (Section 4).  ``progress(fraction)`` is called now and then if given.
    """
    d = Damper(params, u_m(0.0))
    dt = d.coef.dt
    N = int(math.floor(T / dt + 1e-9))
    rows = [_row(d, 0.0, d.u_m, v_m(0.0), d.force(v_m(0.0)), 0, 0)]
    P_u, P_l = [0.0], [0.0]
    every = max(1, N // 100)
    for n in range(N):
        t1 = (n + 1) * dt
        u1 = u_m(t1)
        rep = d.step(u_m((n + 0.5) * dt), u1)
        v1 = v_m(t1)
        rows.append(_row(d, t1, u1, v1, d.force(v1), rep.proj_u, rep.proj_l))
        P_u.append(d.ledger_u.P)
        P_l.append(d.ledger_l.P)
        if progress is not None and n % every == 0:
            progress(n / N)
    return _finish(rows, d, P_u, P_l)


#: Rows a replay hands on at once: 32,768 rows of 20 columns are ~5 MB as arrays (~25 MB
#: while collected as Python tuples), so a replay's memory does not grow with its length.
PART_ROWS = 32_768


class SampleReplay:
    """
    Recorded samples ``(t_k, u_k)`` (ns, m) through the live stepper, fed in parts.

    The samples go through :class:`damper_ros.core.stream.LiveStepper`, the node's
    stream policy, so a replay equals the node fed the same samples at the same
    times.  By default the live rules are off (every sample is a knot, nothing is
    rejected, held or dropped) and the stepper ticks at each sample: ``u_m`` is linear
    between samples, ``v_m`` at a step's end is the slope of the segment holding it
    (0 at ``t_0``, where the damper starts at rest relative to the first sample).
    With ``live`` the rules of ``settings`` apply (gates, stale hold, re-anchor,
    drop) and, in timer mode, the ticks fall on the ``publish_rate`` grid from
    ``t_0``, each after the samples up to its time.  Times in the output are relative
    to ``t_0``; the run ends at the last step at or before the last sample (timer mode
    with ``live``: the last tick).  One row per step.

    :meth:`feed` takes the next samples, :meth:`finish` ends the run; the rows go to
    ``sink`` as :class:`Run` parts of at most :data:`PART_ROWS` rows, in order, so a
    recording of any length (or a long gap between two samples) is replayed in bounded
    memory: ``damper_sim --input BAG`` streams, :func:`run_samples` joins the parts.
    """

    def __init__(self, params: ModelParams, sink: Callable[[Run], None],
                 settings: Optional[NodeSettings] = None, live: bool = False) -> None:
        settings = settings or NodeSettings()
        self._sink = sink
        self._rows: list = []
        self._P_u: list = []
        self._P_l: list = []
        self._t0: Optional[int] = None
        self._last: Optional[int] = None
        self.rows = 0  # rows made so far
        self.stepper = LiveStepper(params, settings, live=live, trace=self._trace)
        self._timer = live and not self.stepper.input_mode
        self._tick_each_sample = not live and not self.stepper.input_mode
        self._tick_ns = settings.tick_ns
        self._next_tick = 0

    def _add(self, row: tuple, P_u: float, P_l: float) -> None:
        self._rows.append(row)
        self._P_u.append(P_u)
        self._P_l.append(P_l)
        self.rows += 1
        if len(self._rows) >= PART_ROWS:
            self._hand_on()

    def _trace(self, model_ns: int, v_m: float, rep: StepReport) -> None:
        d = self.stepper.damper
        self._add(_row(d, (model_ns - self._t0) * 1e-9, d.u_m, v_m, d.force(v_m), rep.proj_u,
                       rep.proj_l), d.ledger_u.P, d.ledger_l.P)

    def feed(self, t_ns: Sequence[int], u: Sequence[float]) -> None:
        """Step through samples ``t_ns`` (int ns, increasing), ``u`` (m); hand on their rows."""
        stepper = self.stepper
        for tk, uk in zip(t_ns, u):
            tk = int(tk)
            if self._t0 is None:
                self._t0 = self._next_tick = tk
            if self._timer:
                while self._next_tick < tk:  # the ticks before this sample
                    stepper.on_tick(self._next_tick)
                    self._next_tick += self._tick_ns
            stepper.on_sample(tk, float(uk))
            if self._tick_each_sample:
                stepper.on_tick(tk)
            if not self.rows and stepper.anchored:  # the anchor: at rest at the first sample
                d = stepper.damper
                self._add(_row(d, 0.0, d.u_m, 0.0, d.force(0.0), 0, 0), 0.0, 0.0)
            self._last = tk
        self._hand_on()

    def finish(self) -> None:
        """End the run (timer mode with ``live``: the tick at or before the last sample)."""
        if self._timer and self._last is not None and self._next_tick <= self._last:
            self.stepper.on_tick(self._next_tick)
            self._next_tick += self._tick_ns
        self._hand_on()

    def _hand_on(self) -> None:
        if self._rows:
            self._sink(_finish(self._rows, self.stepper.damper, self._P_u, self._P_l))
            self._rows, self._P_u, self._P_l = [], [], []


def concat(parts: Sequence[Run]) -> Run:
    """Join the parts of a run (of :class:`SampleReplay`) into one."""
    data = {name: np.concatenate([p.data[name] for p in parts]) for name in COLUMNS}
    extra = {k: np.concatenate([p.extra[k] for p in parts]) for k in parts[-1].extra}
    return Run(data=data, damper=parts[-1].damper, extra=extra)


def run_samples(
    params: ModelParams,
    t: Sequence[float],
    u: Sequence[float],
    progress: Optional[Callable[[float], None]] = None,
    settings: Optional[NodeSettings] = None,
    live: bool = False,
) -> Run:
    """
    Replay recorded samples ``(t_k, u_k)`` (s, m) through the live stepper, on the ``dt`` grid.

    All at once: :class:`SampleReplay` with every sample, which states the rules.
    ``progress(fraction)`` is called now and then if given.
    """
    t_ns = [round(float(x) * 1e9) for x in t]
    parts: list = []
    replay = SampleReplay(params, parts.append, settings, live=live)
    every = max(1, len(t_ns) // 100)
    for i in range(0, len(t_ns), every):
        replay.feed(t_ns[i:i + every], u[i:i + every])
        if progress is not None:
            progress(min(1.0, (i + every) / len(t_ns)))
    replay.finish()
    return concat(parts)


def force_error(t_ref: np.ndarray, F_ref: np.ndarray, t: np.ndarray, F: np.ndarray,
                step: float) -> np.ndarray:
    """
    Return each force's distance from an offline run's force over its time +- one ``step``.

    ``t_ref``, ``F_ref``: a run's ``t`` and ``F_d``; ``t`` and ``F``: the forces to judge and
    their model times on the same axis (s, N).  A model time is defined to one step of the
    scheme (two grids of the same step differ in phase by up to one), and F_d jumps within
    a step at every sample (the velocity of the next segment): the distance is to the range
    the offline force spans over [t - step, t + step], 0 inside it.  A velocity spike leaves
    that range; a time a few microseconds off does not.
    """
    lo = np.interp(t - step, t_ref, F_ref)
    hi = np.interp(t + step, t_ref, F_ref)
    top, bottom = np.maximum(lo, hi), np.minimum(lo, hi)
    a = np.searchsorted(t_ref, t - step, side='right')
    b = np.searchsorted(t_ref, t + step, side='left')
    for j in range(int(np.max(b - a)) if len(t) else 0):  # the rows inside (a step: 2 or 3)
        k = np.minimum(a + j, len(t_ref) - 1)
        inside = a + j < b
        top = np.where(inside, np.maximum(top, F_ref[k]), top)
        bottom = np.where(inside, np.minimum(bottom, F_ref[k]), bottom)
    return np.maximum(0.0, np.maximum(F - top, bottom - F))


@dataclass
class Summary:
    """Figures of a run for the stdout summary."""

    steps: int
    F_min: float
    F_max: float
    proj_counts: dict
    proj_first_t: dict
    max_res_before_proj: dict
    lock_steps: int
    E_max: dict


class SummaryAccumulator:
    """The :class:`Summary` of a run taken in parts (:class:`SampleReplay`), in O(1) memory."""

    _LABELS = ((PROJ_CLOSED, 'closed (t=0)'), (PROJ_OPEN, 'open (t=min R)'))

    def __init__(self) -> None:
        self.rows = 0
        self.F_min = math.inf
        self.F_max = -math.inf
        self.E_max = {'u': -math.inf, 'l': -math.inf}
        self.counts = {(s, label): 0 for s in ('u', 'l') for _, label in self._LABELS}
        self.first: dict = {key: None for key in self.counts}
        self.res = {'u': 0.0, 'l': 0.0}
        self._projected = {'u': False, 'l': False}

    def add(self, part: Run) -> None:
        """Take the rows of ``part`` into the figures."""
        if not len(part):
            return
        t = part['t']
        self.rows += len(part)
        self.F_min = min(self.F_min, float(np.min(part['F_d'])))
        self.F_max = max(self.F_max, float(np.max(part['F_d'])))
        for side in ('u', 'l'):
            self.E_max[side] = max(self.E_max[side], float(np.max(part[f'E_{side}'])))
            proj = part[f'proj_{side}']
            for code, label in self._LABELS:
                hits = np.flatnonzero(proj == code)
                self.counts[(side, label)] += int(hits.size)
                if hits.size and self.first[(side, label)] is None:
                    self.first[(side, label)] = float(t[hits[0]])
            if not self._projected[side]:  # the residual before the first projection of a side
                any_hit = np.flatnonzero(proj != 0)
                stop = int(any_hit[0]) if any_hit.size else len(t)
                if stop:
                    self.res[side] = max(self.res[side],
                                         float(np.max(np.abs(part[f'res_{side}'][:stop]))))
                self._projected[side] = bool(any_hit.size)

    def result(self, damper: Damper) -> Summary:
        """Return the figures of the rows taken, with the final stepper's ``damper``."""
        return Summary(
            steps=self.rows - 1,
            F_min=self.F_min,
            F_max=self.F_max,
            proj_counts=dict(self.counts),
            proj_first_t=dict(self.first),
            max_res_before_proj=dict(self.res),
            lock_steps=damper.lock_steps,
            E_max=dict(self.E_max),
        )


def summarize(run: Run) -> Summary:
    """Return the :class:`Summary` of a whole run."""
    acc = SummaryAccumulator()
    acc.add(run)
    return acc.result(run.damper)


#: Columns of a parameter-grid summary, after the grid's own parameter columns.
GRID_COLUMNS = (
    'F_min',
    'F_max',
    'E_u_max',
    'E_l_max',
    'proj_u_closed',
    'proj_u_open',
    'proj_l_closed',
    'proj_l_open',
    'lock_steps',
    'max_abs_res_minus_P',
)


@dataclass
class GridRun:
    """A parameter grid run in lockstep with :class:`damper_ros.batch.BatchDamper`."""

    params: list[ModelParams]
    t: np.ndarray  # output times, s, shape (M,)
    v_m: np.ndarray  # shape (M,)
    F: np.ndarray  # F_d at the output times, N, shape (M, N)
    summary: dict[str, np.ndarray]  # GRID_COLUMNS, each shape (N,)


def run_grid(
    params: Sequence[ModelParams],
    u_m: Callable[[float], float],
    v_m: Callable[[float], float],
    T: float,
    every: int = 10,
    progress: Optional[Callable[[float], None]] = None,
) -> GridRun:
    """
    Every parameter set of ``params`` on the same analytic input, in lockstep, to ``T`` (s).

    F_d is evaluated every ``every`` steps (and at t = 0); the summary's F and E
    extremes are taken over those outputs.  The numbers are the scalar stepper's.
    """
    from .batch import BatchDamper  # noqa: PLC0415

    b = BatchDamper(list(params), u_m(0.0))
    dt = b.dt
    N = int(math.floor(T / dt + 1e-9))
    ones = np.ones(b.N)
    outs_t, outs_v, outs_F = [0.0], [v_m(0.0)], [b.force(v_m(0.0) * ones).copy()]
    E_max_u, E_max_l = b.energies()
    E_max_u, E_max_l = E_max_u.copy(), E_max_l.copy()
    for n in range(N):
        t1 = (n + 1) * dt
        out = (n + 1) % every == 0 or n == N - 1
        F = b.step(u_m((n + 0.5) * dt) * ones, u_m(t1) * ones, v_m(t1) * ones if out else None)
        if out:
            outs_t.append(t1)
            outs_v.append(v_m(t1))
            outs_F.append(F.copy())
            E_u, E_l = b.energies()
            np.maximum(E_max_u, E_u, out=E_max_u)
            np.maximum(E_max_l, E_l, out=E_max_l)
            if progress is not None and (n // every) % 100 == 0:
                progress(n / N)
    F_all = np.array(outs_F)
    res_u, res_l = b.residuals()
    proj = b.proj
    summary = {
        'F_min': F_all.min(axis=0),
        'F_max': F_all.max(axis=0),
        'E_u_max': E_max_u,
        'E_l_max': E_max_l,
        'proj_u_closed': proj[('u', PROJ_CLOSED)],
        'proj_u_open': proj[('u', PROJ_OPEN)],
        'proj_l_closed': proj[('l', PROJ_CLOSED)],
        'proj_l_open': proj[('l', PROJ_OPEN)],
        'lock_steps': b.lock_steps.copy(),
        'max_abs_res_minus_P': np.maximum(np.abs(res_u - b.P_u), np.abs(res_l - b.P_l)),
    }
    return GridRun(list(params), np.array(outs_t), np.array(outs_v), F_all, summary)
