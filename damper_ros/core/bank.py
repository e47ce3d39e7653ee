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
N dampers behind one stream: the input line and the model of a whole vehicle.

A 4-post rig or a vehicle model publishes all its joints in one ``sensor_msgs/JointState``:
one sample time, N displacements.  :class:`BankInput` is the piecewise-linear input line
of N columns (the single damper's :class:`~damper_ros.core.inputs.PiecewiseLinearInput`,
one time axis, an array of N values per knot); :class:`DamperBank` is the N dampers on the
compiled batch stepper (:class:`~damper_ros.core.batch.BatchDamper`) with the interface the
stream policy drives (:class:`~damper_ros.core.multistream.MultiStepper`): reset,
translate, advance along the line, F_d (2.9) and the energies (3.5).  A step of all N is
one call into the compiled loop; its force at the end of the stretch comes from the same
call.  No rclpy.
"""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

from .batch import _compiled, BatchDamper, STATE_ROWS
from .inputs import PiecewiseLinearInput
from .model import coefficients, PROJ_CLOSED, PROJ_OPEN
from .params import ModelParams
from .reference import project

__all__ = ['BankInput', 'DamperBank']

#: Stretches of at most this many steps keep their velocity rows for the next call of the
#: same length (a tick is 10 steps at 1 kHz and dt 1e-4): the common lengths cost no
#: allocation, a long catch-up does not stay in memory.
KEEP_ROWS = 256


class BankInput(PiecewiseLinearInput):
    """
    ``u_m(t)`` of N dampers through knots ``(t_k, u_k)`` (integer ns; tuples of N floats, m).

    The rules of :class:`~damper_ros.core.inputs.PiecewiseLinearInput`, column by column:
    segment k covers ``(t_{k-1}, t_k]``; before the first knot the first values hold, after
    the last the last values hold with slope 0; at most ``keep`` knots are kept.  Query
    times are doubled integers relative to the stretch's start, so they are exact at any
    epoch (stamps near 2^62 ns included), and the fraction within a segment is one division
    of two integers, as the scalar line computes it.
    """

    def __init__(self, keep: int = 4, compiled: bool = True) -> None:
        super().__init__(keep)
        batch = _compiled() if compiled else None
        # the same walk and numbers compiled (_batch.c: line), or :meth:`_fill`
        self._line = batch.line if batch is not None else None

    def push(self, t_ns: int, u) -> None:
        """Add a knot (N values, m); ``t_ns`` must increase (an equal time replaces it)."""
        super().push(t_ns, tuple(map(float, u)))

    def _fill(self, out: np.ndarray, base2: int, step2: int) -> None:
        """
        Write ``u_m`` at the doubled times ``base2 + j step2``, j = 1..len(out), into ``out``.

        The knots' segments are walked once, as the scalar kernel walks them; each segment's
        rows are one vector operation.  Times are Python integers relative to ``base2``.
        """
        ts, us = self._t, self._u
        rows, top = len(out), len(ts) - 1
        last2 = 2 * ts[top] - base2
        j = 1  # the next row to write (query j*step2)
        k = top
        while k > 0 and 2 * ts[k - 1] - base2 >= step2:
            k -= 1
        while j <= rows:
            q = j * step2
            if q >= last2:
                out[j - 1:] = us[top]
                return
            tb2 = 2 * ts[k] - base2
            while k < top and tb2 < q:
                k += 1
                tb2 = 2 * ts[k] - base2
            if k == 0:
                out[j - 1] = us[0]
                j += 1
                continue
            ta2 = 2 * ts[k - 1] - base2
            # the rows within (t_{k-1}, t_k]; at the last knot itself its value holds
            stop = min(rows, (tb2 - 1 if k == top else tb2) // step2)
            frac = (np.arange(j, stop + 1) * float(step2) - ta2) / float(tb2 - ta2)
            ua = np.array(us[k - 1])
            np.multiply.outer(frac, np.array(us[k]) - ua, out=out[j - 1:stop])
            out[j - 1:stop] += ua
            j = stop + 1

    def value(self, t_ns: int) -> np.ndarray:
        """``u_m`` at ``t_ns`` (m), shape (N,)."""
        if t_ns <= self._t[0]:
            return np.array(self._u[0])
        out = np.empty((1, len(self._u[-1])))
        base = self._t[0] - 1
        self._fill(out, 2 * base, 2 * (t_ns - base))
        return out[0]

    def half_end(self, t_ns: int, dt_ns: int, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``u_m`` at ``t + (j + 1/2) dt`` and ``t + (j + 1) dt`` for ``j < n``: (n, N) each, m."""
        N = len(self._u[-1])
        if self._line is not None:
            half, end = np.empty((n, N)), np.empty((n, N))
            self._line(self._t, self._u, t_ns, dt_ns, half, end)
            return half, end
        both = np.empty((2 * n, N))
        self._fill(both, 2 * t_ns, dt_ns)
        return both[0::2], both[1::2]

    def slope(self, t_ns: int) -> tuple:
        """``d u_m / dt`` of the segment holding ``t_ns``, m/s, a tuple of N."""
        ts = self._t
        if t_ns > ts[-1] or len(ts) < 2:
            return (0.0,) * len(self._u[-1])
        k = self._segment(t_ns)
        if k == 0:
            return (0.0,) * len(self._u[-1])
        span = (ts[k] - ts[k - 1]) * 1e-9
        return tuple([(b - a) / span for a, b in zip(self._u[k - 1], self._u[k])])


class DamperBank:
    """
    N dampers (one ``dt``) as the stream policy drives one: the state of each is its own.

    ``advance`` steps all of them along the input line's rows in one call into the compiled
    batch loop and evaluates F_d (2.9) at the end of the stretch in the same call;
    :meth:`force` returns that force while nothing has moved since (else it evaluates it).
    """

    def __init__(self, params: Sequence[ModelParams], backend: Optional[str] = None) -> None:
        self.params = list(params)
        self.batch = BatchDamper(self.params, backend=backend)
        self.N = self.batch.N
        self.backend = self.batch.backend  # 'c' (compiled loops) or 'numpy'
        self._velocity_rows: dict[int, np.ndarray] = {}  # by steps: v_m of the last step
        self._F = np.empty((1, self.N))  # the compiled loop's force row (read at once)
        compiled = _compiled() if self.backend == 'c' else None
        self._run = compiled.run if compiled else None
        self._energies = compiled.energies if compiled else None
        self._energy_rows()
        self._forced: Optional[tuple[np.ndarray, np.ndarray]] = None  # (v, F) of the state

    # -- state ----------------------------------------------------------------
    @property
    def u_m(self) -> np.ndarray:
        return self.batch.u_m.copy()

    def reset(self, u_m0: np.ndarray) -> None:
        """Every damper's initial state relative to ``u_m0`` (m); ledgers and counters cleared."""
        self.batch.reset(np.asarray(u_m0, dtype=float))
        self._forced = None

    def reset_one(self, j: int, u_m0: float) -> None:
        """Damper ``j``'s initial state relative to ``u_m0`` (m); its ledgers and counters."""
        b, p = self.batch, self.params[j]
        b.u_m[j] = u_m0
        b.U_u[j], b.V_u[j] = u_m0 + p.u_u0, p.v_u0
        b.U_l[j], b.V_l[j] = u_m0 + p.u_l0, p.v_l0
        for row in ('D_u', 'W_u', 'P_u', 'D_l', 'W_l', 'P_l', 'E_d'):
            getattr(b, row)[j] = 0.0
        b._counts[:, j] = 0
        self._rebase(j)
        self._forced = None

    def translate(self, delta: np.ndarray) -> None:
        """Shift ``u_m`` and both sub-pistons of each damper by its ``delta`` (m); see Damper."""
        b = self.batch
        b.u_m += delta
        b.U_u += delta
        b.U_l += delta
        for row in ('D_u', 'W_u', 'P_u', 'D_l', 'W_l', 'P_l'):
            getattr(b, row)[:] = 0.0
        self._rebase()
        self._forced = None

    def snapshot(self) -> tuple:
        """Return every damper's whole state (rows, counts, steps, E0) for :meth:`restore`."""
        b = self.batch
        return b._state.copy(), b._counts.copy(), b.n, b.E0_u.copy(), b.E0_l.copy()

    def restore(self, state: tuple) -> None:
        """Return to a :meth:`snapshot` (the rows are copied in place: the views stay)."""
        b = self.batch
        rows, counts, b.n, E0_u, E0_l = state
        b._state[:] = rows
        b._counts[:] = counts
        b.E0_u, b.E0_l = E0_u.copy(), E0_l.copy()
        self._forced = None

    def _rebase(self, j: Optional[int] = None) -> None:
        """Set the ledgers' E0 to the energy now (after a translation or a reset), J."""
        E_u, E_l = self.energies()
        if j is None:
            self.batch.E0_u, self.batch.E0_l = E_u, E_l
        else:
            self.batch.E0_u[j], self.batch.E0_l[j] = E_u[j], E_l[j]

    def set_params(self, params: Sequence[ModelParams]) -> None:
        """
        Use new parameters from the next step on; each damper's state is kept.

        A state outside the new gap domain is projected (4.1), and the ledgers are re-based
        (E changes with M and K), as :meth:`damper_ros.core.model.Damper.set_params` does.
        """
        old = self.batch
        new = BatchDamper(list(params), backend=old.backend)
        new._state[:] = old._state
        new._counts[:] = old._counts
        for j, p in enumerate(params):
            c = coefficients(p)
            new.U_u[j] = project(c.kern_u, new.U_u[j], new.u_m[j])[0]
            new.U_l[j] = project(c.kern_l, new.U_l[j], new.u_m[j])[0]
        for row in ('D_u', 'W_u', 'P_u', 'D_l', 'W_l', 'P_l'):
            getattr(new, row)[:] = 0.0
        self.batch, self.params = new, list(params)
        self._energy_rows()
        self._rebase()
        self._forced = None

    # -- stepping -------------------------------------------------------------
    def advance(self, u_half: np.ndarray, u_end: np.ndarray, v_end: np.ndarray) -> np.ndarray:
        """
        Step every damper through the rows (shape (n, N), m) and return F_d at the end, N.

        ``v_end`` (m/s, shape (N,)) is v_m at the end: the force comes from the same call.
        """
        n = len(u_end)
        ve = self._velocity_rows.get(n)
        if ve is None:  # v_m is read at the last step only: the rows before stay 0
            ve = np.zeros((n, self.N))
            if n <= KEEP_ROWS:
                self._velocity_rows[n] = ve
        ve[-1] = v_end
        b = self.batch
        if self._run is not None:  # the compiled loop directly: the inputs are ours, checked
            F = self._F
            self._run(b._coef, b._state, b._counts, u_half, u_end, ve, F, None, n, n, False, b.dt)
            b.n += n
        else:
            F, _ = b.run(u_half, u_end, ve, every=n)
        self._forced = (v_end, F[0])
        return F[0]

    def force(self, v_m: np.ndarray) -> np.ndarray:
        """F_d (2.9) at the current state for velocities ``v_m`` (m/s), N, shape (N,)."""
        forced = self._forced
        if forced is not None and forced[0] is v_m:
            return forced[1]
        return self.batch.force(np.broadcast_to(np.asarray(v_m, dtype=float), (self.N,))).copy()

    def _energy_rows(self) -> None:
        """Keep the factors of (3.5) by state row: M/2 for V_u, V_l and K/2 for U_u, U_l."""
        b = self.batch
        self._E_rows = [STATE_ROWS.index(r) for r in ('V_u', 'V_l', 'U_u', 'U_l')]
        self._E_half = np.array([0.5 * b._Mu, 0.5 * b._Ml, b._hKu, b._hKl])

    def energies(self) -> tuple[np.ndarray, np.ndarray]:
        """``(E_u, E_l)`` of (3.5), J, shape (N,): ``M/2 V^2 + K/2 U^2``."""
        if self._energies is not None:
            E = np.empty((2, self.N))
            self._energies(self.batch._state, self._E_half, E)
            return E[0], E[1]
        rows = self.batch._state[self._E_rows]
        x = self._E_half * rows  # (M/2 V) V + (K/2 U) U: the scalar Damper's order of operations
        x *= rows
        E = x[:2] + x[2:]
        return E[0], E[1]

    # -- reporting --------------------------------------------------------------
    def lock_flags(self) -> np.ndarray:
        """Each damper hydraulically locked at its current state (both channels closed)."""
        return self.batch.locked()

    def gaps(self) -> tuple[np.ndarray, np.ndarray]:
        """Return the upper and lower gap (2.12) of every damper at its state, m."""
        b = self.batch
        b._conductance()
        return b._tu.copy(), b._tl.copy()

    @property
    def locked(self) -> bool:
        """Any damper hydraulically locked."""
        return bool(self.lock_flags().any())

    @property
    def lock_steps(self) -> np.ndarray:
        return self.batch.lock_steps.copy()

    @property
    def proj_counts(self) -> dict:
        """Projection counts summed over the dampers (the single damper's keys)."""
        return {key: int(v.sum()) for key, v in self.batch.proj.items()}

    def proj_of(self, j: int) -> dict[str, int]:
        """Damper ``j``'s projection counts by side and bound (the names of the diagnostics)."""
        pc = self.batch.proj
        return {f'proj_{side_name}_{bound_name}': int(pc[(side, bound)][j])
                for side, side_name in (('u', 'upper'), ('l', 'lower'))
                for bound, bound_name in ((PROJ_CLOSED, 'closed'), (PROJ_OPEN, 'open'))}

    @property
    def t(self) -> float:
        """Model steps since the reset times dt, s."""
        return self.batch.n * self.batch.dt
