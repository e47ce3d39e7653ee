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

Each formula is one small function, by the paper's numbering:

* :func:`subpiston_coefficients`: ``C`` and ``C~`` of a sub-piston, (2.1), (2.7)-(2.8).
* :func:`phi`: conductance of one tapered channel, (2.5).
* :func:`theorem1_step`: one step of the scheme (3.4) in the closed form of
  Theorem 1, cancellation-free; :func:`midpoint_step` the same from M, K, C, C~.
* :func:`project`: the projection onto the gap domain ``0 <= t <= min(R_0, R_1)``
  (Section 4's (4.1), extended to the upper bound).
* :func:`main_terms`, :func:`python_main_coefficients`: ``C_m``, ``C~_m`` (2.10)-(2.11)
  with direction-dependent exit areas; :func:`damper_force`: F_d (2.9).
* :func:`python_loop`: the stepping loop of :class:`Damper`, composed of the
  above; compiled in ``_kernel.c`` (see :mod:`damper_ros.core.backend`).
* :class:`Damper`: state, energy ledgers (3.5), projection and lock counters.

The kernel contract: :class:`SubPistonKernel`, :class:`ChannelKernel`,
:class:`MainKernel` and :class:`LoopState` hold the constants and the state
in the field order of the C structures of ``_kernel.c``.

Units are SI: m, s, kg, N, J.  ``u_m`` up is extension; ``F_d`` has the sign
of the velocities, as (2.9) is printed (a resistance: positive while extending).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from math import log1p, sqrt
from typing import NamedTuple, Optional, Sequence

from .backend import Backend, get_backend
from .params import ModelParams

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

#: Projection codes: none, gap held at 0 (closed), gap held at min(R_0, R_1) (open).
PROJ_NONE, PROJ_CLOSED, PROJ_OPEN = 0, -1, 1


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


class SubPistonKernel(NamedTuple):
    """Constants of one sub-piston's step; the layout of ``SubKernel`` in ``_kernel.c``."""

    K: float  # N/m
    two_M_dt: float  # 2 M / dt, N s/m
    a: float  # Theorem 1: 2M/dt + K dt/2 + C, N s/m
    a2: float  # a^2
    c4: float  # 4 C~, N s^2/m^2
    C: float  # (2.1), N s/m
    Ct: float  # (2.1), N s^2/m^2
    rel_lo: float  # bounds of u_s - u_m that keep the gap in its domain, m
    rel_hi: float
    code_lo: int  # projection code at each bound
    code_hi: int


class ChannelKernel(NamedTuple):
    """Constants of (2.5) and the exit areas of one channel; ``Channel`` in ``_kernel.c``."""

    t0: float  # m
    slope: float  # (2.12), dt/d(u_s - u_m)
    t_max: float  # m
    g: float  # (2.5), pi (R1 - R0) / (6 mu L_m), m/(Pa s)
    c1: float  # 2 (R1 - R0), m
    c2: float  # 2 R0, m
    n: float  # number of channels
    e_pos: float  # 2 R0: exit a = pi t (2 R0 - t) for V_m >= 0, m
    e_neg: float  # 2 R1: exit a = pi t (2 R1 - t) for V_m < 0, m


class MainKernel(NamedTuple):
    """Constants of F_d's main-piston terms; ``MainKernel`` in ``_kernel.c`` (flattened)."""

    u: ChannelKernel
    l: ChannelKernel  # noqa: E741 - the paper's subscript
    S_lock: float  # A_m^2 / C_m_max, m^3/(Pa s)
    A2: float  # A_m^2, m^4
    k_dyn: float  # (2.11): rho A_m^3 / (2 C_d^2 pi^2); the pi of the exit areas folded in

    def flat(self) -> tuple:
        """Return the 21 numbers in the order the C structure holds them."""
        return (*self.u, *self.l, self.S_lock, self.A2, self.k_dyn)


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


def theorem1_step(
    k: SubPistonKernel, U: float, V: float, f: float, dt: float
) -> tuple[float, float, float]:
    """
    One step of (3.4) for ``M u'' + C u' + C~|u'|u' + K u = f``; return ``(U1, V1, Vbar)``.

    ``Vbar = (V_n + V_{n+1})/2`` is the unique root of ``C~|Vbar|Vbar + a Vbar + b = 0``
    with ``a = 2M/dt + K dt/2 + C`` and ``b = K U_n - (2M/dt) V_n - f`` (Theorem 1),
    written ``Vbar = -2 b / (a + sqrt(a^2 + 4 C~ |b|))``: the same root as the printed
    formula, free of cancellation and exact as ``C~ -> 0``.  m, m/s, N, s.
    """
    b = k.K * U - k.two_M_dt * V - f  # N
    Vb = -2.0 * b / (k.a + sqrt(k.a2 + k.c4 * abs(b)))  # (3.4), m/s
    return U + Vb * dt, 2.0 * Vb - V, Vb


def midpoint_step(
    U: float, V: float, f: float, M: float, K: float, C: float, Ct: float, dt: float
) -> tuple[float, float, float]:
    """Step (3.4) once from M (kg), K (N/m), C (N s/m), C~ (N s^2/m^2)."""
    return theorem1_step(sub_kernel(SubPistonCoefficients(M, K, C, Ct), dt), U, V, f, dt)


def ledger_increments(k: SubPistonKernel, Vb: float, f: float, dt: float) -> tuple[float, float]:
    """Return one step's dissipation and work (3.5): ``(C Vb^2 + C~|Vb|^3) dt, Vb f dt``, J."""
    return (k.C + k.Ct * abs(Vb)) * Vb * Vb * dt, Vb * f * dt


def project(k: SubPistonKernel, U1: float, u_m: float) -> tuple[float, int]:
    """(4.1) on the whole gap domain: ``U`` (m) with ``U - u_m`` in its bounds, and the code."""
    rel = U1 - u_m
    if rel < k.rel_lo:
        return u_m + k.rel_lo, k.code_lo
    if rel > k.rel_hi:
        return u_m + k.rel_hi, k.code_hi
    return U1, PROJ_NONE


def channel_phi(c: ChannelKernel, rel: float) -> tuple[float, float, float]:
    """
    Return the gap (2.12) ``t`` (clamped against rounding only), ``phi / t^3`` and ``phi`` (2.5).

    ``phi = pi (R1 - R0) t^3 / (6 mu L_m log(2 (R1 - R0)/(2 R0 - t) + 1))``, m^3/(Pa s),
    with ``log1p``: finite on ``0 <= t <= min(R0, R1)`` and 0 at ``t = 0``.
    """
    t = c.t0 + c.slope * rel
    t = 0.0 if t < 0.0 else (c.t_max if t > c.t_max else t)
    g = c.g / log1p(c.c1 / (c.c2 - t))  # 1/(Pa s)
    return t, g, g * t * t * t


def phi(ch: ChannelGeometry, t: float) -> float:
    """Conductance of one tapered channel with gap ``t`` (m), (2.5), m^3/(Pa s)."""
    c = channel_kernel(ch)
    return channel_phi(c._replace(t0=t, slope=0.0), 0.0)[2]


def main_terms(m: MainKernel, rel_u: float, rel_l: float, pos: bool) -> tuple[float, float, bool]:
    """
    Return ``(S, C~_m, locked)`` at ``u_s - u_m``; C~_m for ``V_m >= 0`` if ``pos``.

    ``S = n_u phi_u + n_l phi_l`` gives ``C_m = A_m^2 / S`` (2.10).  When both channels
    are (nearly) closed, ``S`` falls to ``S_lock = A_m^2 / C_m_max``: the damper is
    hydraulically locked, ``S`` is held there (``C_m = C_m_max``, continuous).  C~_m (2.11),
    N s^2/m^2: ``k_dyn sum n (phi/a)^2 phi / S^3`` with the exit areas ``a = pi t (2 R - t)``
    of the flow direction (the low ends, R_0, for ``V_m >= 0``; else R_1).
    """
    tu, gu, ph_u = channel_phi(m.u, rel_u)
    tl, gl, ph_l = channel_phi(m.l, rel_l)
    S = m.u.n * ph_u + m.l.n * ph_l  # (2.10), m^3/(Pa s)
    locked = S <= m.S_lock
    if locked:
        S = m.S_lock
    qu = gu * tu * tu / ((m.u.e_pos if pos else m.u.e_neg) - tu)  # phi/a, pi in k_dyn
    ql = gl * tl * tl / ((m.l.e_pos if pos else m.l.e_neg) - tl)
    return S, m.k_dyn * (m.u.n * qu * qu * ph_u + m.l.n * ql * ql * ph_l) / (S * S * S), locked


def python_main_coefficients(
    m: tuple, rel_u: float, rel_l: float
) -> tuple[float, float, float, bool]:
    """``(C_m, C~_m for V_m >= 0, C~_m for V_m < 0, locked)``; ``m`` a flat MainKernel."""
    mk = m if isinstance(m, MainKernel) else _unflatten(m)
    S, Ct_pos, locked = main_terms(mk, rel_u, rel_l, True)
    _, Ct_neg, _ = main_terms(mk, rel_u, rel_l, False)
    return mk.A2 / S, Ct_pos, Ct_neg, locked  # (2.10), N s/m


def _unflatten(flat: tuple) -> MainKernel:
    return MainKernel(ChannelKernel(*flat[:9]), ChannelKernel(*flat[9:18]), *flat[18:])


def damper_force(
    C_m: float,
    Ct_m: float,
    v_m: float,
    ku: SubPistonKernel,
    V_u: float,
    kl: SubPistonKernel,
    V_l: float,
) -> float:
    """F_d (2.9), N: the main piston at ``v_m`` plus both sub-pistons at ``V_u``, ``V_l`` (m/s)."""
    return (
        (C_m + Ct_m * abs(v_m)) * v_m
        + (ku.C + ku.Ct * abs(V_u)) * V_u
        + (kl.C + kl.Ct * abs(V_l)) * V_l
    )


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
# The stepping loop (reference; compiled as _kernel.loop)
# ---------------------------------------------------------------------------


class LoopState(NamedTuple):
    """The state the loop carries; the 12 items the C loop reads, in order."""

    U_u: float
    V_u: float
    U_l: float
    V_l: float
    D_u: float
    W_u: float
    P_u: float
    D_l: float
    W_l: float
    P_l: float
    n: int
    u_m: float


#: The loop's result: the new state (the fields of LoopState), then the last step's projection
#: codes and the call's counts (projections at each bound, locked steps).
LoopResult = NamedTuple(
    'LoopResult',
    [
        *LoopState.__annotations__.items(),
        ('proj_u', int),
        ('proj_l', int),
        ('n_ulo', int),
        ('n_uhi', int),
        ('n_llo', int),
        ('n_lhi', int),
        ('n_lock', int),
    ],
)


def _sub_step(
    k: SubPistonKernel,
    U: float,
    V: float,
    D: float,
    W: float,
    P: float,
    uh: float,
    ue: float,
    dt: float,
) -> tuple:
    """One sub-piston, one step: (3.4), the ledger (3.5) and the projection (4.1)."""
    f = k.K * uh  # f_{n+1/2} = K u_m, N
    U1, V, Vb = theorem1_step(k, U, V, f, dt)
    dD, dW = ledger_increments(k, Vb, f, dt)
    U, code = project(k, U1, ue)
    if code != PROJ_NONE:
        P += 0.5 * k.K * (U * U - U1 * U1)  # J, energy added by the projection
    return U, V, D + dD, W + dW, P, code


def python_loop(
    ku: SubPistonKernel,
    kl: SubPistonKernel,
    main: tuple,
    dt: float,
    state: tuple,
    u_half: Sequence[float],
    u_end: Sequence[float],
    v_end: Optional[Sequence[float]],
    forces: Optional[list],
) -> LoopResult:
    """
    Step ``min(len(u_half), len(u_end))`` times; append F_d of each step to ``forces`` if given.

    ``u_half[i]``, ``u_end[i]``: u_m (m) at the middle and end of step i; ``v_end[i]``
    (m/s): v_m at its end.  Every step's lock state is counted.  ``main`` is the flat
    MainKernel, ``state`` a :class:`LoopState`.
    """
    mk = _unflatten(main)
    Uu, Vu, Ul, Vl, Du, Wu, Pu, Dl, Wl, Pl, n, ue = state
    pu = pl = PROJ_NONE
    n_ulo = n_uhi = n_llo = n_lhi = n_lock = 0
    with_force = forces is not None
    vs = v_end if with_force else [0.0] * min(len(u_half), len(u_end))
    for uh, ue, v in zip(u_half, u_end, vs):
        n += 1
        Uu, Vu, Du, Wu, Pu, pu = _sub_step(ku, Uu, Vu, Du, Wu, Pu, uh, ue, dt)
        Ul, Vl, Dl, Wl, Pl, pl = _sub_step(kl, Ul, Vl, Dl, Wl, Pl, uh, ue, dt)
        if pu != PROJ_NONE:
            n_ulo, n_uhi = (n_ulo + 1, n_uhi) if pu == ku.code_lo else (n_ulo, n_uhi + 1)
        if pl != PROJ_NONE:
            n_llo, n_lhi = (n_llo + 1, n_lhi) if pl == kl.code_lo else (n_llo, n_lhi + 1)
        S, Ct_m, locked = main_terms(mk, Uu - ue, Ul - ue, v >= 0.0)
        n_lock += locked
        if with_force:
            forces.append(damper_force(mk.A2 / S, Ct_m, v, ku, Vu, kl, Vl))
    return LoopResult(
        Uu, Vu, Ul, Vl, Du, Wu, Pu, Dl, Wl, Pl, n, ue, pu, pl, n_ulo, n_uhi, n_llo, n_lhi, n_lock
    )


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
