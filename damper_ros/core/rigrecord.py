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
The record ``damper_rig --record FILE`` writes: what it published, and when (CSV).

Columns: ``t_ns`` (the sampling instant, ns of the system clock), one displacement column
per joint (``u_m`` for a single damper, else the joint names; m), and ``published_ns`` (the
system clock just before the publish call, ns).  ``published_ns - t_ns`` is how late the rig
published each sample: its planned lateness (``--late-share``, ``--stall``) and any stall of
its own process.  This module is the format's one writer and one reader.
"""

from __future__ import annotations

import csv
from typing import Iterable, NamedTuple, Sequence

import numpy as np

__all__ = ['read_rig_record', 'RigRecord', 'write_rig_record']


class RigRecord(NamedTuple):
    """A rig record: sampling instants, displacements per column, publish instants."""

    t_ns: np.ndarray  # (n,) int64, the sampling instants, ns
    u: dict  # column name -> (n,) float, m
    published_ns: np.ndarray  # (n,) int64, the publish calls, ns

    @property
    def u_m(self) -> np.ndarray:
        """Return the single damper's displacement (the first column), m."""
        return next(iter(self.u.values()))

    def longest_delay_ns(self) -> int:
        """Return the longest time from a sampling instant to its publish call, ns."""
        return int(np.max(self.published_ns - self.t_ns)) if len(self.t_ns) else 0


def write_rig_record(path: str, columns: Sequence[str],
                     rows: Iterable[tuple]) -> None:
    """Write rows of ``(t_ns, published_ns, u per column...)`` to ``path``."""
    with open(path, 'w', encoding='utf-8') as fh:
        fh.write(f"t_ns,{','.join(columns)},published_ns\n")
        fh.writelines(f"{row[0]},{','.join(map(repr, row[2:]))},{row[1]}\n" for row in rows)


def read_rig_record(path: str) -> RigRecord:
    """Read a record :func:`write_rig_record` wrote."""
    with open(path, encoding='utf-8') as fh:
        rows = list(csv.DictReader(fh))
    names = [c for c in (rows[0].keys() if rows else ()) if c not in ('t_ns', 'published_ns')]
    return RigRecord(
        np.array([int(r['t_ns']) for r in rows], dtype=np.int64),
        {c: np.array([float(r[c]) for r in rows]) for c in names},
        np.array([int(r['published_ns']) for r in rows], dtype=np.int64),
    )
