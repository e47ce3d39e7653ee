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
The damper model of Watanabe & Yoshikawa (2024), without ROS.

The parameter-only quantities, by the paper's numbering:

* :func:`subpiston_coefficients`: ``C`` and ``C~`` of a sub-piston, (2.1), (2.7)-(2.8).
* :func:`coefficients`: everything the step needs from a parameter set, computed once: the
  channels' geometry (2.12), the constants of Theorem 1, ``S_lock`` and ``k_dyn`` (2.11).
* :func:`phi`: conductance of one tapered channel, (2.5); :func:`midpoint_step`,
  :func:`integrate_subpiston`: (3.4) from M, K, C, C~ alone.
* :class:`Damper`: state, energy ledgers (3.5), projection and lock counters, stepped by a
  backend (:mod:`damper_ros.core.backend`).

The step's formulas (Theorem 1, the ledger, the projection (4.1), (2.5), (2.9)-(2.11)) are
:mod:`damper_ros.core.reference`, the twin of the compiled kernels, re-exported here.

Units are SI: m, s, kg, N, J.  ``u_m`` up is extension; ``F_d`` has the sign
of the velocities, as (2.9) is printed (a resistance: positive while extending).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import math
from typing import NamedTuple, Optional, Sequence

from .backend import Backend, get_backend
from .params import ModelParams
from .reference import (  # the formulas of the step: re-exported, defined once there
    channel_phi,
    ChannelKernel,
    damper_force,
    LoopResult,
    LoopState,
    main_terms,
    MainKernel,
    PROJ_CLOSED,
    PROJ_NONE,
    PROJ_OPEN,
    project,
    python_loop,
    python_main_coefficients,
    SubPistonKernel,
    theorem1_step,
)

__all__ = [
    'ChannelGeometry',
    'ChannelKernel',
    'Damper',
    'DamperCoefficients',
    'Ledger',
    'LoopResult',
    'LoopState',
    'MainKernel',
    'PROJ_CLOSED',
    'PROJ_NONE',
    'PROJ_OPEN',
    'StepReport',
    'SubPistonCoefficients',
    'SubPistonKernel',
    'coefficients',
    'damper_force',
    'integrate_subpiston',
    'main_terms',
    'midpoint_step',
    'phi',
    'project',
    'python_loop',
    'python_main_coefficients',
    'subpiston_coefficients',
    'theorem1_step',
]


# ---------------------------------------------------------------------------
# Coefficients
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class SubPistonCoefficients:
    """Constants of one sub-piston equation (3.1): ``M u'' + C u' + C~ |u'| u' + K u = K u_m``."""

    M: float  # kg
    K: float  # N/m
    C: float  # (2.1), N s/m
    Ct: float  # (2.1), N s^2/m^2 (the paper's C~)


@dataclass(frozen=True)
class ChannelGeometry:
    """
    One family of tapered main-piston channels, (2.5) and (2.12).

    ``t = t0 + slope (u_s - u_m)`` with ``slope = (R1 - R0) / L_m``; the
    formulas hold on ``0 <= t <= t_max = min(R0, R1)``.
    """

    n: int  # number of channels controlled by this sub-piston
    R0: float  # m, radius at the piston bottom
    R1: float  # m, radius at the piston top
    t0: float  # m, nominal gap
    slope: float  # (2.12), 1 (dt/d(u_s - u_m))
    t_max: float  # m, min(R0, R1)
    g: float  # (2.5), m/(Pa s): pi (R1 - R0) / (6 mu L_m); phi = g t^3 / log(...)
    # bounds of u_s - u_m that keep t in [0, t_max], and the projection code of each
    rel_lo: float
    rel_hi: float
    code_lo: int
    code_hi: int

    def gap(self, rel: float) -> float:
        """(2.12), m: the gap for a relative displacement ``rel = u_s - u_m``."""
        return self.t0 + self.slope * rel


@dataclass(frozen=True)
class DamperCoefficients:
    """Everything the step needs that depends on the parameters only (computed once)."""

    upper: SubPistonCoefficients
    lower: SubPistonCoefficients
    ch_u: ChannelGeometry
    ch_l: ChannelGeometry
    A_m: float  # m^2
    dt: float  # s
    kern_u: SubPistonKernel
    kern_l: SubPistonKernel
    main: MainKernel
    main_flat: tuple  # main.flat(), for the compiled kernel


def subpiston_coefficients(
    mu: float, rho: float, C_d: float, L_s: float, A_s: float, n_s: int, r_s: float
) -> tuple[float, float]:
    """
    ``(C, C~)`` of a sub-piston with ``n_s`` tubes of radius ``r_s`` and length ``L_s``, (2.1).

    Returns N s/m and N s^2/m^2.
    """
    C = 8.0 * mu * L_s * A_s**2 / (n_s * math.pi * r_s**4)  # (2.1), N s/m
    Ct = rho * A_s**3 / (2.0 * C_d**2 * n_s**2 * math.pi**2 * r_s**4)  # (2.1), N s^2/m^2
    return C, Ct


def _channel(n: int, R0: float, R1: float, t0: float, mu: float, L_m: float) -> ChannelGeometry:
    slope = (R1 - R0) / L_m  # (2.12)
    t_max = min(R0, R1)
    rel_closed = (0.0 - t0) / slope  # u_s - u_m where t = 0
    rel_open = (t_max - t0) / slope  # u_s - u_m where t = t_max
    if slope > 0:
        lo, hi, c_lo, c_hi = rel_closed, rel_open, PROJ_CLOSED, PROJ_OPEN
    else:
        lo, hi, c_lo, c_hi = rel_open, rel_closed, PROJ_OPEN, PROJ_CLOSED
    return ChannelGeometry(
        n=n,
        R0=R0,
        R1=R1,
        t0=t0,
        slope=slope,
        t_max=t_max,
        g=math.pi * (R1 - R0) / (6.0 * mu * L_m),  # (2.5)
        rel_lo=lo,
        rel_hi=hi,
        code_lo=c_lo,
        code_hi=c_hi,
    )


def sub_kernel(
    sp: SubPistonCoefficients, dt: float, ch: Optional[ChannelGeometry] = None
) -> SubPistonKernel:
    """Return the constants of Theorem 1's root for one sub-piston (no bounds without ``ch``)."""
    two_M_dt = 2.0 * sp.M / dt
    a = two_M_dt + 0.5 * sp.K * dt + sp.C  # N s/m
    if ch is None:
        bounds = (-math.inf, math.inf, PROJ_NONE, PROJ_NONE)
    else:
        bounds = (ch.rel_lo, ch.rel_hi, ch.code_lo, ch.code_hi)
    return SubPistonKernel(sp.K, two_M_dt, a, a * a, 4.0 * sp.Ct, sp.C, sp.Ct, *bounds)


def channel_kernel(ch: ChannelGeometry) -> ChannelKernel:
    """Return the constants of (2.5) and the exit areas of one channel."""
    return ChannelKernel(
        ch.t0,
        ch.slope,
        ch.t_max,
        ch.g,
        2.0 * (ch.R1 - ch.R0),
        2.0 * ch.R0,
        float(ch.n),
        2.0 * ch.R0,
        2.0 * ch.R1,
    )


def coefficients(p: ModelParams) -> DamperCoefficients:
    """Return all parameter-only quantities of the model, computed once per parameter set."""
    C_u, Ct_u = subpiston_coefficients(p.mu, p.rho, p.C_d, p.L_u, p.A_u, p.n_s_u, p.r_u)
    C_l, Ct_l = subpiston_coefficients(p.mu, p.rho, p.C_d, p.L_l, p.A_l, p.n_s_l, p.r_l)
    dt = p.dt_ns * 1e-9
    upper = SubPistonCoefficients(p.M_u, p.K_u, C_u, Ct_u)
    lower = SubPistonCoefficients(p.M_l, p.K_l, C_l, Ct_l)
    ch_u = _channel(p.n_u, p.R_u0, p.R_u1, p.t_u0, p.mu, p.L_m)
    ch_l = _channel(p.n_l, p.R_l0, p.R_l1, p.t_l0, p.mu, p.L_m)
    main = MainKernel(
        channel_kernel(ch_u),
        channel_kernel(ch_l),
        S_lock=p.A_m**2 / p.C_m_max,  # m^3/(Pa s)
        A2=p.A_m**2,
        k_dyn=p.rho * p.A_m**3 / (2.0 * p.C_d**2) / math.pi**2,
    )  # (2.11)
    return DamperCoefficients(
        upper=upper,
        lower=lower,
        ch_u=ch_u,
        ch_l=ch_l,
        A_m=p.A_m,
        dt=dt,
        kern_u=sub_kernel(upper, dt, ch_u),
        kern_l=sub_kernel(lower, dt, ch_l),
        main=main,
        main_flat=main.flat(),
    )


# ---------------------------------------------------------------------------
# The formulas, each once
# ---------------------------------------------------------------------------


def midpoint_step(
    U: float, V: float, f: float, M: float, K: float, C: float, Ct: float, dt: float
) -> tuple[float, float, float]:
    """Step (3.4) once from M (kg), K (N/m), C (N s/m), C~ (N s^2/m^2)."""
    return theorem1_step(sub_kernel(SubPistonCoefficients(M, K, C, Ct), dt), U, V, f, dt)


def phi(ch: ChannelGeometry, t: float) -> float:
    """Conductance of one tapered channel with gap ``t`` (m), (2.5), m^3/(Pa s)."""
    c = channel_kernel(ch)
    return channel_phi(c._replace(t0=t, slope=0.0), 0.0)[2]


def integrate_subpiston(
    M: float,
    K: float,
    C: float,
    Ct: float,
    dt: float,
    U0: float,
    V0: float,
    f_half: Sequence[float],
) -> tuple[list[float], list[float]]:
    """
    (3.1) alone, no projection: ``len(f_half)`` steps of (3.4) from ``(U0, V0)``.

    ``f_half[n] = f((n + 1/2) dt)`` in N.  Returns ``U_1..U_N`` (m) and ``V_1..V_N`` (m/s).
    """
    k = sub_kernel(SubPistonCoefficients(M, K, C, Ct), dt)
    U, V = U0, V0
    Us, Vs = [], []
    for f in f_half:
        U, V, _ = theorem1_step(k, U, V, f, dt)
        Us.append(U)
        Vs.append(V)
    return Us, Vs


# ---------------------------------------------------------------------------
# The stepper
# ---------------------------------------------------------------------------


class StepReport(NamedTuple):
    """What happened in one step: projection codes per sub-piston, and the lock state after it."""

    proj_u: int
    proj_l: int
    locked: bool


@dataclass
class Ledger:
    """
    Discrete energy law (3.5) of one sub-piston, in J.

    ``E = M/2 V^2 + K/2 U^2`` (absolute ``U``, the paper's definition);
    ``D = sum (C Vbar^2 + C~ |Vbar|^3) dt``; ``W = sum Vbar f dt``;
    ``P`` = sum of the projection defects ``K/2 (U_proj^2 - U^2)``;
    ``residual = E + D - W - E0``, which equals ``P`` up to rounding.
    """

    E0: float = 0.0
    E: float = 0.0
    D: float = 0.0
    W: float = 0.0
    P: float = 0.0

    @property
    def residual(self) -> float:
        return self.E + self.D - self.W - self.E0


class Damper:
    """
    The damper stepper: state, steps of ``dt``, the force and the energy ledgers.

    Usage::

        d = Damper(ModelParams())
        d.reset(u_m0)
        rep = d.step(u_half, u_end)    # u_m at t_n + dt/2 and at t_n + dt
        F = d.force(v_m)               # F_d (2.9) at t_{n+1}, N

    State after each step: ``U_u, V_u, U_l, V_l`` (absolute sub-piston
    displacements in m and velocities in m/s), ``u_m``, the step count ``n``, the
    gaps ``t_u, t_l`` (m), the main-piston coefficients, ``proj_counts`` and
    ``lock_steps`` (steps that ended hydraulically locked).  ``backend`` names
    the loops that run (:func:`damper_ros.core.backend.get_backend`).
    """

    def __init__(
        self, params: ModelParams, u_m0: float = 0.0, backend: Optional[str | Backend] = None
    ) -> None:
        self.backend = backend if isinstance(backend, Backend) else get_backend(backend)
        self.params = params
        self.coef = coefficients(params)
        self.reset(u_m0)

    # -- parameters -----------------------------------------------------------
    def set_params(self, params: ModelParams) -> tuple[int, int]:
        """
        Use new parameters from the next step on; the state is kept.

        The ledgers are re-based (``E0`` := the energy under the new parameters,
        ``D = W = P = 0``) because ``E`` itself changes with ``M`` and ``K``.  A
        kept state outside the new gap domain is projected; the projection codes
        ``(proj_u, proj_l)`` are returned.  If the coefficients do not change (only
        initial values did), nothing but the stored parameters changes.
        """
        coef = coefficients(params)
        self.params = params
        if coef == self.coef:  # e.g. only initial values changed: they matter at the next reset
            return PROJ_NONE, PROJ_NONE
        self.coef = coef
        self.U_u, pu = project(coef.kern_u, self.U_u, self.u_m)
        self.U_l, pl = project(coef.kern_l, self.U_l, self.u_m)
        self._rebase_ledgers()
        self._update_main()
        return pu, pl

    # -- state ----------------------------------------------------------------
    def reset(self, u_m0: float = 0.0) -> None:
        """Set the initial state relative to ``u_m0`` (m): ``U = u_m0 + u_s0``."""
        p = self.params
        self.n = 0
        self.u_m = float(u_m0)
        self.U_u, self.V_u = self.u_m + p.u_u0, p.v_u0
        self.U_l, self.V_l = self.u_m + p.u_l0, p.v_l0
        self.proj_counts = {
            ('u', PROJ_CLOSED): 0,
            ('u', PROJ_OPEN): 0,
            ('l', PROJ_CLOSED): 0,
            ('l', PROJ_OPEN): 0,
        }
        self.lock_steps = 0
        self.ledger_u = Ledger()
        self.ledger_l = Ledger()
        self._rebase_ledgers()
        self._update_main()

    def translate(self, delta: float) -> None:
        """
        Shift ``u_m`` and both sub-pistons by ``delta`` (m); relative positions, velocities kept.

        Gaps and forces are unchanged; the ledgers are re-based since ``E`` uses
        absolute displacements.  (Used when an input stream resumes after a gap.)
        """
        self.u_m += delta
        self.U_u += delta
        self.U_l += delta
        self._rebase_ledgers()
        self._update_main()

    def snapshot(self) -> tuple:
        """Return the state for :meth:`restore`: sub-pistons, u_m, steps, ledgers, counts."""
        return (self.n, self.u_m, self.U_u, self.V_u, self.U_l, self.V_l,
                dataclasses.replace(self.ledger_u), dataclasses.replace(self.ledger_l),
                dict(self.proj_counts), self.lock_steps)

    def restore(self, state: tuple) -> None:
        """Return to a :meth:`snapshot`: the model then steps on as if nothing had come since."""
        (self.n, self.u_m, self.U_u, self.V_u, self.U_l, self.V_l, lu, ll, pc,
         self.lock_steps) = state
        self.ledger_u, self.ledger_l = dataclasses.replace(lu), dataclasses.replace(ll)
        self.proj_counts = dict(pc)
        self._update_main()

    def _rebase_ledgers(self) -> None:
        for led, sp, U, V in (
            (self.ledger_u, self.coef.upper, self.U_u, self.V_u),
            (self.ledger_l, self.coef.lower, self.U_l, self.V_l),
        ):
            led.E0 = led.E = 0.5 * sp.M * V * V + 0.5 * sp.K * U * U  # (3.5), J
            led.D = led.W = led.P = 0.0

    @property
    def t(self) -> float:
        """Model time since the reset, s."""
        return self.n * self.coef.dt

    @property
    def t_u(self) -> float:
        """Upper gap (2.12), m."""
        return self.coef.ch_u.gap(self.U_u - self.u_m)

    @property
    def t_l(self) -> float:
        """Lower gap (2.12), m."""
        return self.coef.ch_l.gap(self.U_l - self.u_m)

    # -- stepping ---------------------------------------------------------------
    def step(self, u_half: float, u_end: float) -> StepReport:
        """
        Advance both sub-pistons by one ``dt``.

        ``u_half``, ``u_end``: main-piston displacement (m) at ``t_n + dt/2`` (enters
        as ``f_{n+1/2} = K u_m``) and at ``t_{n+1}`` (the projection bound and the gaps).
        """
        return self.advance((u_half,), (u_end,))

    def advance(self, u_half: Sequence[float], u_end: Sequence[float]) -> StepReport:
        """Advance ``len(u_end)`` steps (u_m at each middle and end, m); report the last."""
        return self._run(u_half, u_end, None, None)

    def advance_with_forces(
        self, u_half: Sequence[float], u_end: Sequence[float], v_end: Sequence[float]
    ) -> tuple[StepReport, list[float]]:
        """
        Advance as :meth:`advance`; also return F_d (2.9) at the end of every step, N.

        ``v_end[i]`` (m/s) is v_m at the end of step i.
        """
        forces: list[float] = []
        return self._run(u_half, u_end, v_end, forces), forces

    def _run(self, u_half, u_end, v_end, forces) -> StepReport:
        c = self.coef
        lu, ll = self.ledger_u, self.ledger_l
        # the loop's result in the order of LoopResult (the C kernel returns a plain tuple)
        (Uu, Vu, Ul, Vl, lu.D, lu.W, lu.P, ll.D, ll.W, ll.P, self.n, self.u_m, pu, pl,
         n_ulo, n_uhi, n_llo, n_lhi, n_lock) = self.backend.loop(
            c.kern_u, c.kern_l, c.main_flat, c.dt,
            (self.U_u, self.V_u, self.U_l, self.V_l, lu.D, lu.W, lu.P, ll.D, ll.W, ll.P,
             self.n, self.u_m),
            u_half, u_end, v_end, forces)
        self.U_u, self.V_u, self.U_l, self.V_l = Uu, Vu, Ul, Vl
        lu.E = 0.5 * c.upper.M * Vu * Vu + 0.5 * c.upper.K * Uu * Uu  # (3.5), J
        ll.E = 0.5 * c.lower.M * Vl * Vl + 0.5 * c.lower.K * Ul * Ul
        if n_ulo or n_uhi or n_llo or n_lhi:
            ku, kl, pc = c.kern_u, c.kern_l, self.proj_counts
            pc[('u', ku.code_lo)] += n_ulo
            pc[('u', ku.code_hi)] += n_uhi
            pc[('l', kl.code_lo)] += n_llo
            pc[('l', kl.code_hi)] += n_lhi
        self.lock_steps += n_lock
        return StepReport(pu, pl, self._update_main())

    # -- the main piston, (2.9)-(2.12) -----------------------------------------
    def _update_main(self) -> bool:
        """Main-piston coefficients at the current gaps; return the lock state."""
        self.C_m, self.Ct_m_pos, self.Ct_m_neg, self.locked = self.backend.main_coefficients(
            self.coef.main_flat, self.U_u - self.u_m, self.U_l - self.u_m
        )
        return self.locked

    def force(self, v_m: float) -> float:
        """
        Damper force F_d (2.9) at the current state for main-piston velocity ``v_m`` (m/s), N.

        Sign: that of the velocities (positive while extending), as (2.9) is printed.
        """
        Ct_m = self.Ct_m_pos if v_m >= 0.0 else self.Ct_m_neg
        return damper_force(
            self.C_m, Ct_m, v_m, self.coef.kern_u, self.V_u, self.coef.kern_l, self.V_l
        )
