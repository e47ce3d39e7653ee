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
N independent dampers stepped in lockstep with numpy (parameter sweeps, dyno characterisation).

Each damper has its own parameters and its own input; all share one ``dt``.
The formulas are those of :mod:`damper_ros.core.reference` (Theorem 1, the ledger,
the projection, F_d), on the same kernel constants, written as in-place numpy
operations on preallocated buffers: at N = 10,000 the temporaries of plain
expressions cost more than the arithmetic.  Theorem 1's root is written
``b / (-a/2 - sqrt(a^2/4 + C~|b|))``, the same number as the scalar form (the
scalings by 2 and 4 are exact), one operation fewer.  Each damper's numbers
equal the scalar stepper's (tested to 1e-12).

    b = BatchDamper([ModelParams(r_u=r, r_l=r) for r in radii])
    for n in range(N):
        F = b.step(u_half, u_end, v_end)    # arrays of shape (N,) in m, m, m/s; F in N
    F, E = b.run(U_half, U_end, V_end, every=10)   # (steps, N) inputs: all steps in one call

``run`` takes all steps at once; where ``_batch.c`` is built it is one compiled loop
over the arrays (vectorised, the dampers in cache-sized blocks), otherwise ``step`` in a
loop.  Both give the scalar stepper's numbers to rounding (test/test_batch.py).

No rclpy.
"""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

from .backend import reference_chosen
from .model import coefficients, PROJ_CLOSED, PROJ_OPEN
from .params import ModelParams

__all__ = ['BatchDamper', 'COEF_ROWS', 'STATE_ROWS', 'COUNT_ROWS', 'compiled_batch_available']

#: The rows of the coefficient table, per sub-piston (suffix u, l) then per channel, then the
#: main piston; the order of the enums of ``_batch.c``.
COEF_ROWS = tuple(
    [
        name + side
        for side in 'ul'
        for name in ('K', 'tM', 'a', 'a2', 'c4', 'lo', 'hi', 'C', 'Ct')
    ]
    + [
        name.format(side)
        for side in 'ul'
        for name in ('t0{}', 's{}', 'tm{}', 'g{}', 'c1{}', 'c2{}', 'n{}', 'e{}_pos', 'e{}_neg')
    ]
    + ['S_lock', 'A2', 'k_dyn']
)
#: The state rows (attributes of the same names): sub-pistons, ``u_m`` and the F_d ledger.
STATE_ROWS = ('U_u', 'V_u', 'D_u', 'W_u', 'P_u', 'U_l', 'V_l', 'D_l', 'W_l', 'P_l', 'u_m', 'E_d')
#: The counter rows: projections per side and bound, and steps in hydraulic lock.
COUNT_ROWS = ('_n_ulo', '_n_uhi', '_n_llo', '_n_lhi', 'lock_steps')


def _compiled():
    try:
        from . import _batch  # noqa: PLC0415
    except ImportError:  # not built (no C compiler where the package was installed)
        return None
    assert (_batch.NCOEF, _batch.NSTATE, _batch.NCOUNT) == (
        len(COEF_ROWS),
        len(STATE_ROWS),
        len(COUNT_ROWS),
    )
    return _batch


def compiled_batch_available() -> bool:
    """Return True if the compiled batch loop (``_batch.c``) is built."""
    return _compiled() is not None


def _batch_backend(name: Optional[str]) -> str:
    """``'c'`` or ``'numpy'`` (None: ``'c'`` where built, unless ``DAMPER_ROS_BACKEND=python``)."""
    if name is None:
        name = 'numpy' if reference_chosen() or not compiled_batch_available() else 'c'
    if name not in ('c', 'numpy'):
        raise ValueError(f"batch backend {name!r}: expected 'c' or 'numpy'")
    if name == 'c' and not compiled_batch_available():
        raise ValueError("batch backend 'c': the compiled loop is not built (no C compiler)")
    return name


class BatchDamper:
    """
    State, ledgers and counters of N dampers as arrays of shape ``(N,)``.

    Attributes after each step: ``U_u, V_u, U_l, V_l`` (m, m/s), ``u_m`` (m),
    ``D_u, W_u, P_u, D_l, W_l, P_l`` (J, see :class:`damper_ros.core.model.Ledger`),
    ``proj`` (counts per damper, keyed like ``Damper.proj_counts``), ``lock_steps`` (locked
    at the steps where F_d is evaluated), ``E_d`` (J, the work of F_d, see :meth:`run`).
    """

    def __init__(
        self,
        params: Sequence[ModelParams],
        u_m0: np.ndarray | float = 0.0,
        backend: Optional[str] = None,
    ) -> None:
        if not params:
            raise ValueError('BatchDamper needs at least one parameter set')
        coefs = [coefficients(p) for p in params]
        dts = {c.dt for c in coefs}
        if len(dts) != 1:
            raise ValueError(f'all dampers of a batch share one dt; got {sorted(dts)}')
        self.params = list(params)
        self.dt = dt = dts.pop()
        self.N = len(params)
        self.backend = _batch_backend(backend)
        # Structure of arrays: one contiguous row per coefficient (COEF_ROWS), per state
        # variable (STATE_ROWS) and per counter (COUNT_ROWS); the attributes are views of the
        # rows (rows of a transposed (N, k) array would be strided views, and every operation
        # on them markedly slower: docs/OPTIMISATION.md).  The compiled loop takes the tables.
        table = []
        for c in coefs:
            row = []
            for k in (c.kern_u, c.kern_l):  # the kernel's constants (SubPistonKernel)
                row += [k.K, k.two_M_dt, k.a, k.a2, k.c4, k.rel_lo, k.rel_hi, k.C, k.Ct]
            table.append(row + list(c.main_flat))
        self._coef = np.ascontiguousarray(np.array(table, dtype=float).T)
        assert self._coef.shape[0] == len(COEF_ROWS)
        for name, values in zip(COEF_ROWS, self._coef):
            setattr(self, '_' + name, values)
        # the numpy path's pre-scaled forms: -a/2, a^2/4, C~, C dt, C~ dt (see _sub), K/2
        self._pre_u = (-0.5 * self._au, 0.25 * self._a2u, 0.25 * self._c4u, self._Cu * dt,
                       self._Ctu * dt)
        self._pre_l = (-0.5 * self._al, 0.25 * self._a2l, 0.25 * self._c4l, self._Cl * dt,
                       self._Ctl * dt)
        self._hKu, self._hKl = 0.5 * self._Ku, 0.5 * self._Kl
        self._deu, self._del = self._eu_pos - self._eu_neg, self._el_pos - self._el_neg
        k0 = coefs[0]  # the projection codes are the same for every valid geometry
        self._code_u = (k0.kern_u.code_lo, k0.kern_u.code_hi)
        self._code_l = (k0.kern_l.code_lo, k0.kern_l.code_hi)
        self._Mu = np.array([c.upper.M for c in coefs], dtype=float)
        self._Ml = np.array([c.lower.M for c in coefs], dtype=float)
        self._init = np.ascontiguousarray(
            np.array([[p.u_u0, p.v_u0, p.u_l0, p.v_l0] for p in params], dtype=float).T
        )
        self._state = np.zeros((len(STATE_ROWS), self.N))
        self._counts = np.zeros((len(COUNT_ROWS), self.N), dtype=np.int64)
        for name, values in zip(STATE_ROWS, self._state):
            setattr(self, name, values)
        for name, values in zip(COUNT_ROWS, self._counts):
            setattr(self, name, values)
        self.reset(u_m0)

    def reset(self, u_m0: np.ndarray | float = 0.0) -> None:
        """Set the initial state relative to ``u_m0`` (m); clear the ledgers and counters."""
        N = self.N
        self._state[:] = 0.0
        self._counts[:] = 0
        self.u_m[:] = np.broadcast_to(np.asarray(u_m0, dtype=float), (N,))
        u0, v0, l0, w0 = self._init
        np.add(self.u_m, u0, out=self.U_u)
        np.add(self.u_m, l0, out=self.U_l)
        self.V_u[:], self.V_l[:] = v0, w0
        self.n = 0
        (
            self._f,
            self._b,
            self._t1,
            self._t2,
            self._t3,
            self._U1,
            self._S,
            self._F,
            self._tu,
            self._tl,
            self._gu_b,
            self._gl_b,
            self._phu,
            self._phl,
        ) = np.zeros((14, N))
        self._below, self._above = np.zeros(N, dtype=bool), np.zeros(N, dtype=bool)
        self.E0_u, self.E0_l = self.energies()

    # -- one step ---------------------------------------------------------------
    # The arithmetic below is Damper.advance's, element by element, written with
    # in-place numpy operations on preallocated buffers: at N = 10,000 the
    # temporaries of the plain expressions cost more than the arithmetic.
    def _sub(
        self, U, V, U1, uh, ue, K, tM, nha, qa2, qc4, Cdt, Ctdt, lo, hi, hK, D, W, P, n_lo, n_hi
    ) -> None:
        """
        (3.4) by Theorem 1, ledger (3.5) and projection (4.1) for one sub-piston of every damper.

        Updates ``U`` (m), ``V`` (m/s), ``D``, ``W``, ``P`` (J) and the counters in place.
        Coefficients are pre-scaled once (``nha = -a/2``, ``qa2 = a^2/4``, ``qc4 = C~``,
        ``Cdt = C dt``, ``Ctdt = C~ dt``), so a step is about 30 array operations
        when no damper meets a bound; the projection's operations run only when one does.
        """
        f, b, t1, t2 = self._f, self._b, self._t1, self._t2
        below, above = self._below, self._above
        dt = self.dt
        np.multiply(K, uh, out=f)  # f_{n+1/2} = K u_m, N
        np.multiply(K, U, out=b)  # b = K U_n - (2M/dt) V_n - f, N
        np.multiply(tM, V, out=t1)
        b -= t1
        b -= f
        # Vb = -2 b / (a + sqrt(a^2 + 4 C~ |b|)) = b / (-a/2 - sqrt(a^2/4 + C~ |b|)): the same
        # number (scaling by 2 and 4 is exact), one operation fewer; m/s
        np.abs(b, out=t1)
        t1 *= qc4
        t1 += qa2
        np.sqrt(t1, out=t1)
        np.subtract(nha, t1, out=t1)
        np.divide(b, t1, out=t1)
        Vb = t1
        np.multiply(Vb, 2.0, out=t2)  # V_{n+1} = 2 Vb - V_n, m/s
        np.subtract(t2, V, out=V)
        np.multiply(
            Vb, dt, out=t2
        )  # U1 = U_n + Vb dt, m (into U; kept in U1 only if a bound is met)
        U += t2
        np.abs(Vb, out=t2)  # D += (C + C~|Vb|) Vb^2 dt, J
        t2 *= Ctdt
        t2 += Cdt
        t2 *= Vb
        t2 *= Vb
        D += t2
        np.multiply(Vb, f, out=t2)  # W += Vb f dt, J
        t2 *= dt
        W += t2
        np.subtract(U, ue, out=t1)  # rel = U1 - u_m, m
        np.less(t1, lo, out=below)
        np.greater(t1, hi, out=above)
        lo_hit, hi_hit = below.any(), above.any()
        if lo_hit or hi_hit:  # (4.1) onto the whole gap domain, where a bound is crossed
            np.copyto(U1, U)
            if lo_hit:
                np.add(ue, lo, out=t2)
                np.copyto(U, t2, where=below)
                n_lo += below
            if hi_hit:
                np.add(ue, hi, out=t2)
                np.copyto(U, t2, where=above)
                n_hi += above
            np.multiply(U, U, out=t2)  # P += K/2 (U_proj^2 - U1^2), J (0 where nothing crossed)
            np.multiply(U1, U1, out=t1)
            t2 -= t1
            t2 *= hK
            P += t2

    def step(
        self, u_half: np.ndarray, u_end: np.ndarray, v_end: Optional[np.ndarray] = None
    ) -> Optional[np.ndarray]:
        """
        One ``dt`` for every damper (inputs in m, shape ``(N,)``).

        With ``v_end`` (m/s), returns F_d (2.9) at the end of the step, N, shape
        ``(N,)`` (an array reused by the next step: copy it to keep it).  Without
        it, the force is not evaluated (call :meth:`force` when an output is due).
        """
        self._sub(
            self.U_u,
            self.V_u,
            self._U1,
            u_half,
            u_end,
            self._Ku,
            self._tMu,
            *self._pre_u,
            self._lou,
            self._hiu,
            self._hKu,
            self.D_u,
            self.W_u,
            self.P_u,
            self._n_ulo,
            self._n_uhi,
        )
        self._sub(
            self.U_l,
            self.V_l,
            self._U1,
            u_half,
            u_end,
            self._Kl,
            self._tMl,
            *self._pre_l,
            self._lol,
            self._hil,
            self._hKl,
            self.D_l,
            self.W_l,
            self.P_l,
            self._n_llo,
            self._n_lhi,
        )
        np.copyto(self.u_m, u_end)
        self.n += 1
        return None if v_end is None else self.force(v_end)

    def _gap(self, U, t0, s, t_max, g, c1, c2, t, gout, ph) -> None:
        """Write the gap (2.12) into ``t``, ``phi/t^3`` (2.5) into ``gout`` and phi into ``ph``."""
        np.subtract(U, self.u_m, out=t)
        t *= s
        t += t0
        np.maximum(t, 0.0, out=t)  # (np.clip is slower than the pair)
        np.minimum(t, t_max, out=t)
        np.subtract(c2, t, out=gout)
        np.divide(c1, gout, out=gout)
        np.log1p(gout, out=gout)
        np.divide(g, gout, out=gout)
        np.multiply(gout, t, out=ph)
        ph *= t
        ph *= t

    def _conductance(self) -> np.ndarray:
        """Write the gaps (2.12), phi (2.5) and S = n_u phi_u + n_l phi_l into the buffers."""
        tu, tl, gu, gl, phu, phl = self._tu, self._tl, self._gu_b, self._gl_b, self._phu, self._phl
        S = self._S
        self._gap(
            self.U_u, self._t0u, self._su, self._tmu, self._gu, self._c1u, self._c2u, tu, gu, phu
        )
        self._gap(
            self.U_l, self._t0l, self._sl, self._tml, self._gl, self._c1l, self._c2l, tl, gl, phl
        )
        np.multiply(self._nu, phu, out=S)  # S = n_u phi_u + n_l phi_l
        np.multiply(self._nl, phl, out=self._t1)
        S += self._t1
        return S

    def locked(self) -> np.ndarray:
        """Each damper hydraulically locked at its state (S at or below S_lock), shape (N,)."""
        return self._conductance() <= self._S_lock

    def force(self, v: np.ndarray) -> np.ndarray:
        """F_d (2.9) at the current state for main-piston velocities ``v`` (m/s), N."""
        tu, tl, gu, gl, phu, phl = self._tu, self._tl, self._gu_b, self._gl_b, self._phu, self._phl
        t1, t2, t3, S, out, pos = self._t1, self._t2, self._t3, self._S, self._F, self._below
        self._conductance()
        np.less_equal(S, self._S_lock, out=self._above)
        self.lock_steps += self._above
        np.maximum(S, self._S_lock, out=S)  # hydraulic lock: C_m held at C_m_max
        np.greater_equal(v, 0.0, out=pos)  # exits at the low ends for V_m >= 0, else the high ends
        # q = phi / a (pi folded into k_dyn): g t^2 / (2 R_exit - t), R_exit chosen by a blend
        np.multiply(pos, self._deu, out=t1)
        t1 += self._eu_neg
        t1 -= tu
        np.multiply(gu, tu, out=t2)
        t2 *= tu
        t2 /= t1  # q_u
        t2 *= t2
        t2 *= phu
        t2 *= self._nu  # n_u q_u^2 phi_u
        np.multiply(pos, self._del, out=t1)
        t1 += self._el_neg
        t1 -= tl
        np.multiply(gl, tl, out=t3)
        t3 *= tl
        t3 /= t1  # q_l
        t3 *= t3
        t3 *= phl
        t3 *= self._nl
        t2 += t3
        t2 *= self._k_dyn
        np.multiply(S, S, out=t1)
        t1 *= S
        t2 /= t1  # C~_m, (2.11)
        np.abs(v, out=t1)  # (A2/S + C~_m |v|) v
        t1 *= t2
        np.divide(self._A2, S, out=t3)
        t1 += t3
        np.multiply(t1, v, out=out)
        for Vs, C, Ct in ((self.V_u, self._Cu, self._Ctu), (self.V_l, self._Cl, self._Ctl)):
            np.abs(Vs, out=t1)  # + (C + C~ |V|) V for each sub-piston
            t1 *= Ct
            t1 += C
            t1 *= Vs
            out += t1
        return out

    # -- many steps ----------------------------------------------------------------
    def run(
        self,
        u_half: np.ndarray,
        u_end: np.ndarray,
        v_end: np.ndarray,
        every: int = 1,
        ledger: bool = False,
        work_out: bool = False,
    ) -> tuple[np.ndarray, Optional[np.ndarray]]:
        """
        Step every damper through the rows of ``u_half``, ``u_end``, ``v_end`` (m, m, m/s).

        The inputs are arrays of shape ``(steps, N)``.  Returns ``(F, E)``: F_d (2.9), N,
        after every ``every``-th step, shape ``(steps // every, N)``; and, with
        ``work_out``, the F_d ledger ``E_d`` (J) at the same steps, else None.  With
        ``ledger`` F_d is evaluated at every step and its work ``E_d += F_d V_m dt`` (J)
        accumulated (the energy the damper takes from the input: over a cycle, the area of
        the force-displacement loop).  The compiled loop (``_batch.c``) runs where it is
        built; the numpy steps otherwise, with the same numbers to rounding.
        """
        arrays = [np.ascontiguousarray(a, dtype=float) for a in (u_half, u_end, v_end)]
        steps = arrays[0].shape[0]
        if any(a.shape != (steps, self.N) for a in arrays):
            raise ValueError(f'inputs of shape (steps, {self.N}) expected')
        if every < 1:
            raise ValueError(f'every = {every}: at least 1 expected')
        n_out = steps // every
        F = np.empty((n_out, self.N))
        E = np.empty((n_out, self.N)) if work_out else None
        if self.backend == 'c':
            _compiled().run(
                self._coef, self._state, self._counts, *arrays, F, E, steps, every, ledger, self.dt
            )
            self.n += steps
            return F, E
        uh, ue, ve = arrays
        for k in range(steps):
            out = (k + 1) % every == 0
            Fk = self.step(uh[k], ue[k], ve[k] if (out or ledger) else None)
            if ledger:
                self.E_d += Fk * ve[k] * self.dt
            if out:
                F[(k + 1) // every - 1] = Fk
                if E is not None:
                    E[(k + 1) // every - 1] = self.E_d
        return F, E

    # -- reporting ----------------------------------------------------------------
    def energies(self) -> tuple[np.ndarray, np.ndarray]:
        """``(E_u, E_l)`` of (3.5), J, shape ``(N,)``."""
        return (
            0.5 * self._Mu * self.V_u * self.V_u + self._hKu * self.U_u * self.U_u,
            0.5 * self._Ml * self.V_l * self.V_l + self._hKl * self.U_l * self.U_l,
        )

    def residuals(self) -> tuple[np.ndarray, np.ndarray]:
        """``E + D - W - E0`` per sub-piston, J (equals ``P`` up to rounding)."""
        E_u, E_l = self.energies()
        return E_u + self.D_u - self.W_u - self.E0_u, E_l + self.D_l - self.W_l - self.E0_l

    @property
    def proj(self) -> dict[tuple[str, int], np.ndarray]:
        """Projection counts per damper, keyed ``(side, PROJ_CLOSED | PROJ_OPEN)``."""
        (ulo, uhi), (llo, lhi) = self._code_u, self._code_l
        out = {
            ('u', ulo): self._n_ulo,
            ('u', uhi): self._n_uhi,
            ('l', llo): self._n_llo,
            ('l', lhi): self._n_lhi,
        }
        assert set(out) == {
            ('u', PROJ_CLOSED),
            ('u', PROJ_OPEN),
            ('l', PROJ_CLOSED),
            ('l', PROJ_OPEN),
        }
        return out
