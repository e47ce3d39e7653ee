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
Design sweeps: one dyno characteristic per design, for a grid or a Latin hypercube of designs.

A design is the base parameters with the swept ones set.  Its characteristic, on a
fixed-stroke dyno programme (:class:`damper_ros.core.dyno.Programme`): the extension and
compression peak forces at each peak velocity (N), the energy dissipated per cycle there
(J, the work ledger over the measured cycle) and the knee velocities (m/s) of both curves.

The designs are cut into chunks; :func:`run_chunk` runs one chunk as one batch of the batch
stepper (designs x points dampers).  A chunk's result depends on its designs only (each
damper's arithmetic is its own), so any split over processes or machines gives the same
numbers.  No rclpy (``damper_sweep`` distributes the chunks with Dask).
"""

from __future__ import annotations

import itertools
from typing import Sequence

import numpy as np

from .dyno import _measure, _simulate, knee_velocity, Programme
from .params import ModelParams, SPECS

__all__ = ['characteristic_columns', 'grid_designs', 'lhs_designs', 'run_chunk']


def _check_names(ranges: dict[str, tuple[float, float]]) -> None:
    for name, (lo, hi) in ranges.items():
        if name not in SPECS or SPECS[name].kind is not float:
            raise ValueError(f'--vary {name}: not a double parameter of the model')
        for x in (lo, hi):
            SPECS[name].check(float(x))
        if not lo < hi:
            raise ValueError(f'--vary {name}={lo}:{hi}: expected low < high')


def grid_designs(base: ModelParams, ranges: dict[str, tuple[float, float]], n: int) -> np.ndarray:
    """Return ``n`` even values per swept parameter, all combinations; (designs, names)."""
    _check_names(ranges)
    axes = [np.linspace(lo, hi, n) for lo, hi in ranges.values()]
    return np.array(list(itertools.product(*axes)), dtype=float)


def lhs_designs(
    base: ModelParams, ranges: dict[str, tuple[float, float]], n: int, seed: int = 0
) -> np.ndarray:
    """``n`` designs of a Latin hypercube (scipy.stats.qmc) over the ranges; (n, names)."""
    from scipy.stats import qmc  # noqa: PLC0415

    _check_names(ranges)
    unit = qmc.LatinHypercube(d=len(ranges), seed=seed).random(n)
    lo = np.array([r[0] for r in ranges.values()])
    hi = np.array([r[1] for r in ranges.values()])
    return lo + unit * (hi - lo)


def characteristic_columns(programme: Programme) -> list[str]:
    """Return the names of the characteristic's columns, in :func:`run_chunk`'s order."""
    cols = []
    for p in programme.points:
        v = f'{p.peak_velocity:.4g}'
        cols += [f'F_ext@{v}', f'F_comp@{v}', f'energy@{v}']
    return cols + ['knee_ext', 'knee_comp']


def run_chunk(
    base: ModelParams, names: Sequence[str], rows: np.ndarray, programme: Programme
) -> np.ndarray:
    """
    Return the characteristics of the designs ``rows`` (values of ``names``), shape (rows, k).

    One batch of ``len(rows) * len(programme.points)`` dampers; columns as
    :func:`characteristic_columns`.  A design the model refuses is a row of NaN.
    """
    pts = programme.points
    designs, ok = [], []
    for row in rows:
        try:
            designs.append(base.replace(**{n: float(v) for n, v in zip(names, row)}))
            ok.append(True)
        except ValueError:
            ok.append(False)
    out = np.full((len(rows), 3 * len(pts) + 2), np.nan)
    if not designs:
        return out
    cols_p = [d for d in designs for _ in pts]
    t, F, E, _, every, _ = _simulate(cols_p, list(pts) * len(designs), programme, True)
    h = every * base.dt
    good = np.flatnonzero(ok)
    for i, r in enumerate(good):
        ext, comp = [], []
        for j, p in enumerate(pts):
            col = i * len(pts) + j
            c = _measure(p, t, F[:, col], E[:, col], h)
            out[r, 3 * j:3 * j + 3] = c.F_ext, c.F_comp, c.work
            ext.append(c.F_ext)
            comp.append(c.F_comp)
        v = [p.peak_velocity for p in pts]
        out[r, -2:] = knee_velocity(v, ext), knee_velocity(v, comp)
    return out
