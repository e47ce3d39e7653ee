"""The damper model of Watanabe & Yoshikawa (2024), without ROS.

Contents, by the paper's numbering:

* :func:`subpiston_coefficients` - ``C`` and ``C~`` of a sub-piston, (2.1)/(2.7)-(2.8).
* :func:`phi` - flow conductance of one tapered channel, (2.5).
* :func:`midpoint_step` - one step of the structure-preserving scheme (3.4) in the
  closed form of Theorem 1 (cancellation-free, see ``docs/MODEL.md``).
* :class:`Damper` - the stepper: both sub-pistons, the projection onto the gap
  domain ``0 <= t <= min(R_0, R_1)`` (Section 4's (4.1), extended), the energy
  ledger (3.5) per sub-piston and the damper force ``F_d`` (2.9)-(2.12).
* :class:`PiecewiseLinearInput` - ``u_m(t)`` through samples, shared by the
  node and the offline simulator so that both step on identical inputs.

Units are SI: m, s, kg, N, J.  Sign convention: ``u_m`` up is extension;
``F_d`` has the sign of the velocities, as (2.9) is printed (a resistance
magnitude: positive while extending).
"""

from __future__ import annotations

import math
import os
from contextlib import contextmanager
from dataclasses import dataclass
from itertools import repeat
from math import log1p, sqrt
from typing import Iterator, NamedTuple, Optional, Sequence

from .params import ModelParams

__all__ = [
    "SubPistonCoefficients",
    "ChannelGeometry",
    "DamperCoefficients",
    "subpiston_coefficients",
    "phi",
    "midpoint_step",
    "integrate_subpiston",
    "StepReport",
    "Ledger",
    "Damper",
    "PiecewiseLinearInput",
    "PROJ_NONE",
    "PROJ_CLOSED",
    "PROJ_OPEN",
]

#: Projection codes (the ``proj_u``/``proj_l`` columns): none, gap held at 0, gap held at min(R_0, R_1).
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
    """One family of tapered main-piston channels, (2.5) and (2.12).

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
    k_dyn: float  # (2.10), kg/m^3 m^6: rho A_m^3 / (2 C_d^2)
    S_lock: float  # m^3/(Pa s): A_m^2 / C_m_max, the conductance below which the damper is locked
    dt: float  # s
    # per sub-piston constants of the stepping loop: K, 2M/dt, a, a^2, 4 C~, C, C~,
    # and the projection bounds of u_s - u_m with their codes (see Damper.advance)
    kern_u: tuple = ()
    kern_l: tuple = ()
    # the main-piston constants of the force in the stepping loop (see Damper.advance)
    kern_main: tuple = ()
    # the constants of _main_coefficients, for the compiled kernel's main_coefficients
    kern_mc: tuple = ()


def subpiston_coefficients(mu: float, rho: float, C_d: float, L_s: float, A_s: float,
                           n_s: int, r_s: float) -> tuple[float, float]:
    """``(C, C~)`` of a sub-piston with ``n_s`` tubes of radius ``r_s`` and length ``L_s``, (2.1).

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
    return ChannelGeometry(n=n, R0=R0, R1=R1, t0=t0, slope=slope, t_max=t_max,
                           g=math.pi * (R1 - R0) / (6.0 * mu * L_m),  # (2.5)
                           rel_lo=lo, rel_hi=hi, code_lo=c_lo, code_hi=c_hi)


def coefficients(p: ModelParams) -> DamperCoefficients:
    """All parameter-only quantities of the model, computed once per parameter set."""
    C_u, Ct_u = subpiston_coefficients(p.mu, p.rho, p.C_d, p.L_u, p.A_u, p.n_s_u, p.r_u)
    C_l, Ct_l = subpiston_coefficients(p.mu, p.rho, p.C_d, p.L_l, p.A_l, p.n_s_l, p.r_l)
    dt = p.dt_ns * 1e-9
    upper = SubPistonCoefficients(p.M_u, p.K_u, C_u, Ct_u)
    lower = SubPistonCoefficients(p.M_l, p.K_l, C_l, Ct_l)
    ch_u = _channel(p.n_u, p.R_u0, p.R_u1, p.t_u0, p.mu, p.L_m)
    ch_l = _channel(p.n_l, p.R_l0, p.R_l1, p.t_l0, p.mu, p.L_m)
    return DamperCoefficients(
        upper=upper, lower=lower, ch_u=ch_u, ch_l=ch_l,
        A_m=p.A_m,
        k_dyn=p.rho * p.A_m**3 / (2.0 * p.C_d**2),  # (2.10)
        S_lock=p.A_m**2 / p.C_m_max,
        dt=dt,
        kern_u=_kernel(upper, ch_u, dt),
        kern_l=_kernel(lower, ch_l, dt),
        kern_main=_channel_kernel(ch_u) + _channel_kernel(ch_l) + (
            p.A_m**2 / p.C_m_max, p.A_m**2, p.rho * p.A_m**3 / (2.0 * p.C_d**2) / math.pi**2),
        kern_mc=tuple(float(x) for x in (
            ch_u.t0, ch_u.slope, ch_u.t_max, ch_u.g, ch_u.R0, ch_u.R1, ch_u.n,
            ch_l.t0, ch_l.slope, ch_l.t_max, ch_l.g, ch_l.R0, ch_l.R1, ch_l.n,
            p.A_m**2 / p.C_m_max, p.A_m, p.rho * p.A_m**3 / (2.0 * p.C_d**2))),
    )


def _channel_kernel(ch: ChannelGeometry) -> tuple:
    """Constants of (2.5) and the exit areas of one channel for the stepping loop.

    ``pi`` of the exit area ``a = pi t (2 R - t)`` is folded into ``k_dyn / pi^2``.
    """
    return (ch.t0, ch.slope, ch.t_max, ch.g, 2.0 * (ch.R1 - ch.R0), 2.0 * ch.R0, ch.n,
            2.0 * ch.R0, 2.0 * ch.R1)


def _kernel(sp: SubPistonCoefficients, ch: ChannelGeometry, dt: float) -> tuple:
    """The constants of Theorem 1's root for one sub-piston, computed once (see :func:`midpoint_step`)."""
    two_M_dt = 2.0 * sp.M / dt
    a = two_M_dt + 0.5 * sp.K * dt + sp.C  # N s/m
    return (sp.K, two_M_dt, a, a * a, 4.0 * sp.Ct, sp.C, sp.Ct,
            ch.rel_lo, ch.rel_hi, ch.code_lo, ch.code_hi)


def _phi_over_t3(ch: ChannelGeometry, t: float) -> float:
    """``phi / t^3`` of (2.5), 1/(Pa s): finite for every ``t`` in the domain, ``t = 0`` included."""
    return ch.g / math.log1p(2.0 * (ch.R1 - ch.R0) / (2.0 * ch.R0 - t))


def phi(ch: ChannelGeometry, t: float) -> float:
    """Conductance of one tapered channel with gap ``t``, (2.5), m^3/(Pa s).

    ``phi = pi (R1 - R0) t^3 / (6 mu L_m log(2 (R1 - R0)/(2 R0 - t) + 1))``,
    evaluated with ``log1p``; finite on ``0 <= t <= min(R0, R1)`` and 0 at ``t = 0``.
    """
    return _phi_over_t3(ch, t) * t * t * t


def _main_coefficients(c: "DamperCoefficients", rel_u: float, rel_l: float) -> tuple[float, float, float, bool]:
    """See :func:`_main_coefficients_py`; compiled as ``damper_ros.core._kernel.main_coefficients``."""
    if _main_coefficients_c is not None:
        return _main_coefficients_c(c.kern_mc, rel_u, rel_l)
    return _main_coefficients_py(c, rel_u, rel_l)


def _main_coefficients_py(c: "DamperCoefficients", rel_u: float,
                          rel_l: float) -> tuple[float, float, float, bool]:
    """``(C_m, C~_m for V_m >= 0, C~_m for V_m < 0, locked)`` at relative displacements ``u_s - u_m``.

    ``C_m = A_m^2 / S`` with ``S = n_u phi_u + n_l phi_l`` (2.10), N s/m.  When both
    channels are (nearly) closed, ``S`` falls below ``S_lock = A_m^2 / C_m_max``: the
    damper is hydraulically locked, ``S`` is held at ``S_lock`` (so ``C_m = C_m_max``,
    continuous) and ``locked`` is True.  ``C~_m`` (2.11), N s^2/m^2, uses the exit
    areas of each flow direction: the low ends (``R_0``) for ``V_m >= 0``, the high
    ends (``R_1``) otherwise.
    """
    cu, cl = c.ch_u, c.ch_l
    # gaps (2.12), clamped against rounding only (the projection keeps them in the domain)
    tu = min(max(cu.t0 + cu.slope * rel_u, 0.0), cu.t_max)
    tl = min(max(cl.t0 + cl.slope * rel_l, 0.0), cl.t_max)
    gu = _phi_over_t3(cu, tu)  # (2.5)
    gl = _phi_over_t3(cl, tl)
    ph_u = gu * tu * tu * tu  # (2.5), m^3/(Pa s)
    ph_l = gl * tl * tl * tl
    S = cu.n * ph_u + cl.n * ph_l  # m^3/(Pa s)
    locked = S <= c.S_lock
    if locked:
        S = c.S_lock
    C_m = c.A_m * c.A_m / S  # (2.10), N s/m
    k = c.k_dyn / (S * S * S)
    # (2.11): n/a^2 (phi/S)^3 = n (phi/a)^2 phi / S^3
    qu, ql = _phi_over_exit(tu, cu.R0, gu), _phi_over_exit(tl, cl.R0, gl)
    Ct_pos = k * (cu.n * qu * qu * ph_u + cl.n * ql * ql * ph_l)
    qu, ql = _phi_over_exit(tu, cu.R1, gu), _phi_over_exit(tl, cl.R1, gl)
    Ct_neg = k * (cu.n * qu * qu * ph_u + cl.n * ql * ql * ph_l)
    return C_m, Ct_pos, Ct_neg, locked


def _phi_over_exit(t: float, R_exit: float, ph_over_t3: float) -> float:
    """``phi / a`` with the exit area ``a = pi t (2 R_exit - t)``, without dividing by ``t``; m/(Pa s)."""
    return ph_over_t3 * t * t / (math.pi * (2.0 * R_exit - t))


# ---------------------------------------------------------------------------
# The scheme (3.4), Theorem 1
# ---------------------------------------------------------------------------

def midpoint_step(U: float, V: float, f: float, M: float, K: float, C: float, Ct: float,
                  dt: float) -> tuple[float, float, float]:
    """One step of (3.4) for ``M u'' + C u' + C~|u'|u' + K u = f``; returns ``(U1, V1, Vbar)``.

    ``Vbar = (V_n + V_{n+1})/2`` is the unique root of
    ``C~|Vbar|Vbar + a Vbar + b = 0`` with ``a = 2M/dt + K dt/2 + C`` and
    ``b = K U_n - (2M/dt) V_n - f`` (Theorem 1), written as
    ``Vbar = -2 b / (a + sqrt(a^2 + 4 C~ |b|))``: the same root as the printed
    formula, free of cancellation and exact as ``C~ -> 0``.
    Units: m, m/s, N, kg, N/m, N s/m, N s^2/m^2, s.
    """
    two_M_dt = 2.0 * M / dt
    a = two_M_dt + 0.5 * K * dt + C  # N s/m
    b = K * U - two_M_dt * V - f  # N
    Vbar = -2.0 * b / (a + math.sqrt(a * a + 4.0 * Ct * abs(b)))  # m/s
    return U + Vbar * dt, 2.0 * Vbar - V, Vbar


def integrate_subpiston(M: float, K: float, C: float, Ct: float, dt: float, U0: float, V0: float,
                        f_half: Sequence[float]) -> tuple[list[float], list[float]]:
    """(3.1) alone, no projection: ``len(f_half)`` steps of (3.4) from ``(U0, V0)``.

    ``f_half[n] = f((n + 1/2) dt)`` in N.  Returns the lists ``U_1..U_N`` (m) and
    ``V_1..V_N`` (m/s).  The loop of :func:`midpoint_step` with its constants
    computed once; used to compare the scheme with other integrators.
    """
    two_M_dt = 2.0 * M / dt
    a = two_M_dt + 0.5 * K * dt + C
    a2, c4 = a * a, 4.0 * Ct
    U, V = U0, V0
    Us, Vs = [], []
    for f in f_half:
        b = K * U - two_M_dt * V - f
        Vb = -2.0 * b / (a + sqrt(a2 + c4 * abs(b)))
        U += Vb * dt
        V = 2.0 * Vb - V
        Us.append(U)
        Vs.append(V)
    return Us, Vs


class StepReport(NamedTuple):
    """What happened in one step: projection codes per sub-piston, and the lock state after it."""

    proj_u: int
    proj_l: int
    locked: bool


@dataclass
class Ledger:
    """Discrete energy law (3.5) of one sub-piston, in J.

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


def _loop_py(kern_u: tuple, kern_l: tuple, kern_main: Optional[tuple], dt: float, state: tuple,
             u_half: Sequence[float], u_end: Sequence[float], v_end: Optional[Sequence[float]],
             forces: Optional[list]) -> tuple:
    """The stepping loop of :meth:`Damper.advance`, in Python (the C kernel ``_kernel.loop`` is the same).

    ``state`` = ``(U_u, V_u, U_l, V_l, D_u, W_u, P_u, D_l, W_l, P_l, n, u_m)``; returns the new
    state followed by ``(proj_u, proj_l, n_ulo, n_uhi, n_llo, n_lhi, n_lock)`` (last step's
    projection codes, projections per bound, locked steps).  With ``kern_main`` (and lists
    ``v_end``, ``forces``) F_d at the end of every step is appended to ``forces``.
    Steps: ``min(len(u_half), len(u_end)[, len(v_end)])``.
    """
    Ku, tMu, au, a2u, c4u, Cu, Ctu, lou, hiu, clu, chu = kern_u
    Kl, tMl, al, a2l, c4l, Cl, Ctl, lol, hil, cll, chl = kern_l
    hKu, hKl = 0.5 * Ku, 0.5 * Kl
    Uu, Vu, Ul, Vl, Du, Wu, Pu, Dl, Wl, Pl, n, ue = state
    n_ulo = n_uhi = n_llo = n_lhi = 0  # projections at each bound in this call
    n_lock = 0
    with_force = kern_main is not None
    if with_force:
        (t0u, su, tmu, gu_, c1u, c2u, nu, eu_pos, eu_neg,
         t0l, sl, tml, gl_, c1l, c2l, nl, el_pos, el_neg, S_lock, A2, k_dyn) = kern_main
        append = forces.append
    pu = pl = PROJ_NONE
    for uh, ue, v in zip(u_half, u_end, v_end if with_force else repeat(0.0)):
        n += 1
        # upper sub-piston: (3.4) by Theorem 1, cancellation-free root
        f = Ku * uh  # N
        b = Ku * Uu - tMu * Vu - f  # N
        Vb = -2.0 * b / (au + sqrt(a2u + c4u * abs(b)))  # m/s, (V_n + V_{n+1})/2
        U1 = Uu + Vb * dt
        Vu = 2.0 * Vb - Vu
        Du += (Cu + Ctu * abs(Vb)) * Vb * Vb * dt  # (3.5), J
        Wu += Vb * f * dt  # (3.5), J
        rel = U1 - ue
        if rel < lou:  # (4.1) on the whole gap domain
            Uu = ue + lou
            Pu += hKu * (Uu * Uu - U1 * U1)  # J, energy added by the projection
            pu = clu
            n_ulo += 1
        elif rel > hiu:
            Uu = ue + hiu
            Pu += hKu * (Uu * Uu - U1 * U1)
            pu = chu
            n_uhi += 1
        else:
            Uu = U1
            pu = PROJ_NONE
        # lower sub-piston: the same
        f = Kl * uh
        b = Kl * Ul - tMl * Vl - f
        Vb = -2.0 * b / (al + sqrt(a2l + c4l * abs(b)))
        U1 = Ul + Vb * dt
        Vl = 2.0 * Vb - Vl
        Dl += (Cl + Ctl * abs(Vb)) * Vb * Vb * dt
        Wl += Vb * f * dt
        rel = U1 - ue
        if rel < lol:
            Ul = ue + lol
            Pl += hKl * (Ul * Ul - U1 * U1)
            pl = cll
            n_llo += 1
        elif rel > hil:
            Ul = ue + hil
            Pl += hKl * (Ul * Ul - U1 * U1)
            pl = chl
            n_lhi += 1
        else:
            Ul = U1
            pl = PROJ_NONE
        if with_force:
            # F_d (2.9) at the end of the step: gaps (2.12), phi (2.5), C_m and C~_m (2.10)-(2.11)
            tu = t0u + su * (Uu - ue)
            tu = 0.0 if tu < 0.0 else (tmu if tu > tmu else tu)  # rounding only
            tl = t0l + sl * (Ul - ue)
            tl = 0.0 if tl < 0.0 else (tml if tl > tml else tl)
            gu = gu_ / log1p(c1u / (c2u - tu))  # phi_u / t_u^3
            gl = gl_ / log1p(c1l / (c2l - tl))
            ph_u = gu * tu * tu * tu  # m^3/(Pa s)
            ph_l = gl * tl * tl * tl
            S = nu * ph_u + nl * ph_l
            if S <= S_lock:  # hydraulic lock: C_m held at C_m_max
                S = S_lock
                n_lock += 1
            if v >= 0.0:  # exits at the low ends, a = pi t (2 R_0 - t); pi is in k_dyn
                qu = gu * tu * tu / (eu_pos - tu)
                ql = gl * tl * tl / (el_pos - tl)
            else:  # exits at the high ends, a = pi t (2 R_1 - t)
                qu = gu * tu * tu / (eu_neg - tu)
                ql = gl * tl * tl / (el_neg - tl)
            Ct_m = k_dyn * (nu * qu * qu * ph_u + nl * ql * ql * ph_l) / (S * S * S)
            append((A2 / S + Ct_m * abs(v)) * v + (Cu + Ctu * abs(Vu)) * Vu
                   + (Cl + Ctl * abs(Vl)) * Vl)  # (2.9), N
    return (Uu, Vu, Ul, Vl, Du, Wu, Pu, Dl, Wl, Pl, n, ue, pu, pl, n_ulo, n_uhi, n_llo, n_lhi, n_lock)


def _half_end_py(ts: list, us: list, t_ns: int, dt_ns: int, n: int) -> tuple[list[float], list[float]]:
    """:meth:`PiecewiseLinearInput.half_end` on knots ``ts`` (int ns) and values ``us`` (m), in Python.

    Times doubled and taken relative to ``2 t_ns``: small exact integers (the kernel's
    64-bit arithmetic gives the same), and the fraction in a segment is one correctly
    rounded division of two of them.
    """
    top = len(ts) - 1
    base2 = 2 * t_ns
    last2, last_u = 2 * ts[-1] - base2, us[-1]
    k = top
    while k > 0 and 2 * ts[k - 1] - base2 >= dt_ns:
        k -= 1
    # the segment (k-1, k] in use: ends (doubled ns, relative) and values (m)
    ta2, ua = (2 * ts[k - 1] - base2, us[k - 1]) if k > 0 else (0, 0.0)
    tb2, ub = 2 * ts[k] - base2, us[k]
    half, end = [], []
    for j in range(1, 2 * n + 1):
        q = j * dt_ns  # doubled query time, ns, relative
        if q >= last2:
            u = last_u
        else:
            while k < top and tb2 < q:
                k += 1
                ta2, ua = tb2, ub
                tb2, ub = 2 * ts[k] - base2, us[k]
            u = ub if k == 0 else ua + (ub - ua) * ((q - ta2) / (tb2 - ta2))
        (half if j & 1 else end).append(u)
    return half, end


try:  # the same loops compiled (damper_ros/_kernel.c): the same operations in the same order
    from . import _kernel as _compiled
except ImportError:  # not built (no C compiler where the package was installed)
    _compiled = None


def _use_kernel(on: bool) -> None:
    """Run the compiled loops (``on``, if built) or the Python reference ones: the one switch."""
    global _loop, _half_end, _main_coefficients_c
    k = _compiled if on else None
    _loop = k.loop if k else _loop_py
    _half_end = k.half_end if k else _half_end_py
    _main_coefficients_c = k.main_coefficients if k else None


# DAMPER_ROS_PURE_PYTHON=1: the Python reference, for tests and benchmarks
_use_kernel(os.environ.get("DAMPER_ROS_PURE_PYTHON") != "1")
#: True if the compiled kernel is in use.
COMPILED = _main_coefficients_c is not None


@contextmanager
def python_loops() -> Iterator[None]:
    """Run the Python reference loops inside the ``with`` block (benchmarks: kernel against Python)."""
    _use_kernel(False)
    try:
        yield
    finally:
        _use_kernel(COMPILED)


class Damper:
    """The damper stepper: state, one step of ``dt``, the force and the energy ledgers.

    Usage::

        d = Damper(ModelParams())
        d.reset(u_m0)
        rep = d.step(u_half, u_end)    # u_m at t_n + dt/2 and at t_n + dt
        F = d.force(v_m)               # F_d (2.9) at t_{n+1}, N

    State after each step: ``U_u, V_u, U_l, V_l`` (absolute sub-piston
    displacements in m and velocities in m/s), ``u_m``, the step count ``n``,
    the gaps ``t_u, t_l`` (m) and the main-piston coefficients.
    """

    def __init__(self, params: ModelParams, u_m0: float = 0.0) -> None:
        self.params = params
        self.coef = coefficients(params)
        self.reset(u_m0)

    # -- parameters -----------------------------------------------------------
    def set_params(self, params: ModelParams) -> tuple[int, int]:
        """Use new parameters from the next step on; the state is kept.

        The ledgers are re-based (``E0`` := the energy under the new parameters,
        ``D = W = P = 0``) because ``E`` itself changes with ``M`` and ``K``.
        If the kept state puts a gap outside its new domain it is projected;
        the projection codes ``(proj_u, proj_l)`` are returned.  If the
        coefficients do not change (only initial values did), nothing but the
        stored parameters changes.
        """
        coef = coefficients(params)
        self.params = params
        if coef == self.coef:  # e.g. only initial values changed: they matter at the next reset
            return PROJ_NONE, PROJ_NONE
        self.coef = coef
        self.U_u, pu = self._project(self.coef.ch_u, self.U_u)
        self.U_l, pl = self._project(self.coef.ch_l, self.U_l)
        self._rebase_ledgers()
        self._update_main()
        return pu, pl

    # -- state ----------------------------------------------------------------
    def reset(self, u_m0: float = 0.0) -> None:
        """Initial state from the parameters, relative to ``u_m0`` (m): ``U = u_m0 + u_s0``."""
        p = self.params
        self.n = 0
        self.u_m = float(u_m0)
        self.U_u, self.V_u = self.u_m + p.u_u0, p.v_u0
        self.U_l, self.V_l = self.u_m + p.u_l0, p.v_l0
        self.proj_counts = {("u", PROJ_CLOSED): 0, ("u", PROJ_OPEN): 0,
                            ("l", PROJ_CLOSED): 0, ("l", PROJ_OPEN): 0}
        self.lock_steps = 0
        self.ledger_u = Ledger()
        self.ledger_l = Ledger()
        self._rebase_ledgers()
        self._update_main()

    def translate(self, delta: float) -> None:
        """Shift ``u_m`` and both sub-pistons by ``delta`` (m), keeping relative positions and velocities.

        Gaps and forces are unchanged; the ledgers are re-based since ``E`` uses
        absolute displacements.  (Used when an input stream resumes after a gap.)
        """
        self.u_m += delta
        self.U_u += delta
        self.U_l += delta
        self._rebase_ledgers()
        self._update_main()

    def _rebase_ledgers(self) -> None:
        for led, sp, U, V in ((self.ledger_u, self.coef.upper, self.U_u, self.V_u),
                              (self.ledger_l, self.coef.lower, self.U_l, self.V_l)):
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
    def _project(self, ch: ChannelGeometry, U: float) -> tuple[float, int]:
        rel = U - self.u_m
        if rel < ch.rel_lo:
            return self.u_m + ch.rel_lo, ch.code_lo
        if rel > ch.rel_hi:
            return self.u_m + ch.rel_hi, ch.code_hi
        return U, PROJ_NONE

    def step(self, u_half: float, u_end: float) -> StepReport:
        """Advance both sub-pistons by one ``dt``.

        ``u_half``, ``u_end``: main-piston displacement (m) at ``t_n + dt/2``
        (enters as ``f_{n+1/2} = K u_m``) and at ``t_{n+1}`` (the projection
        bound and the gaps of the new state).
        """
        return self.advance((u_half,), (u_end,))

    def advance(self, u_half: Sequence[float], u_end: Sequence[float],
                v_end: Optional[Sequence[float]] = None, forces: Optional[list] = None) -> StepReport:
        """Advance by ``len(u_end)`` steps of ``dt``; report the last step.

        ``u_half[i]``, ``u_end[i]``: u_m (m) at the middle and at the end of step i.
        If ``forces`` is a list, F_d (2.9) at the end of every step is appended to
        it, with ``v_end[i]`` (m/s) as v_m, and every step's lock state is counted;
        otherwise the main-piston coefficients are evaluated once, after the last
        step (the node publishes once per tick).

        This is the hot path, so both sub-pistons and the force are written out in
        one loop (:func:`_loop_py`, compiled as ``damper_ros.core._kernel.loop``).  The formulas are those of
        :func:`midpoint_step` (Theorem 1), the ledger (3.5), :meth:`_project` (4.1)
        and :func:`_main_coefficients` (2.9)-(2.12); tests check the loop against
        them and against the paper's printed formulas.
        """
        c = self.coef
        lu, ll = self.ledger_u, self.ledger_l
        (Uu, Vu, Ul, Vl, Du, Wu, Pu, Dl, Wl, Pl, n, ue, pu, pl, n_ulo, n_uhi, n_llo, n_lhi, n_lock) = _loop(
            c.kern_u, c.kern_l, c.kern_main if forces is not None else None, c.dt,
            (self.U_u, self.V_u, self.U_l, self.V_l, lu.D, lu.W, lu.P, ll.D, ll.W, ll.P, self.n, self.u_m),
            u_half, u_end, v_end, forces)
        self.n = n
        self.u_m = ue
        self.U_u, self.V_u, self.U_l, self.V_l = Uu, Vu, Ul, Vl
        lu.D, lu.W, lu.P, ll.D, ll.W, ll.P = Du, Wu, Pu, Dl, Wl, Pl
        hKu, hKl = 0.5 * c.kern_u[0], 0.5 * c.kern_l[0]
        lu.E = 0.5 * c.upper.M * Vu * Vu + hKu * Uu * Uu  # (3.5), J
        ll.E = 0.5 * c.lower.M * Vl * Vl + hKl * Ul * Ul
        clu, chu, cll, chl = c.kern_u[9], c.kern_u[10], c.kern_l[9], c.kern_l[10]
        if n_ulo or n_uhi or n_llo or n_lhi:
            for key, count in ((("u", clu), n_ulo), (("u", chu), n_uhi), (("l", cll), n_llo), (("l", chl), n_lhi)):
                self.proj_counts[key] += count
        locked = self._update_main()
        self.lock_steps += n_lock if forces is not None else locked
        return StepReport(pu, pl, locked)

    # -- the main piston, (2.9)-(2.12) -----------------------------------------
    def _update_main(self) -> bool:
        """Main-piston coefficients at the current gaps (see :func:`_main_coefficients`); the lock state."""
        self.C_m, self.Ct_m_pos, self.Ct_m_neg, self.locked = _main_coefficients(
            self.coef, self.U_u - self.u_m, self.U_l - self.u_m)
        return self.locked

    def force(self, v_m: float) -> float:
        """Damper force F_d (2.9) at the current state for main-piston velocity ``v_m`` (m/s), N.

        Sign: that of the velocities (positive while extending), as (2.9) is printed.
        """
        up, lo = self.coef.upper, self.coef.lower
        Ct_m = self.Ct_m_pos if v_m >= 0.0 else self.Ct_m_neg
        Vu, Vl = self.V_u, self.V_l
        return ((self.C_m * v_m + Ct_m * abs(v_m) * v_m)  # (2.9), main piston
                + (up.C * Vu + up.Ct * abs(Vu) * Vu)  # upper sub-piston
                + (lo.C * Vl + lo.Ct * abs(Vl) * Vl))  # lower sub-piston


class PiecewiseLinearInput:
    """``u_m(t)`` through samples ``(t_k, u_k)`` (integer nanoseconds, metres).

    Segment ``k`` covers ``(t_{k-1}, t_k]``: :meth:`slope` at a sample time is
    the slope of the segment that ends there (the step that ends at ``t_k``
    uses the samples up to ``t_k``).  Before the first sample, the first value
    holds; beyond the last one, the last value holds and the slope is 0.
    Queries must not go backwards in time by more than ``keep`` samples; old
    samples are dropped, so memory stays bounded in a long-running node.
    """

    def __init__(self, keep: int = 4) -> None:
        self._t: list[int] = []
        self._u: list[float] = []
        self._keep = max(2, keep)

    def __len__(self) -> int:
        return len(self._t)

    def push(self, t_ns: int, u: float) -> None:
        """Add a sample; ``t_ns`` must increase (an equal time replaces the last value)."""
        if self._t and t_ns <= self._t[-1]:
            if t_ns == self._t[-1]:
                self._u[-1] = u
                return
            raise ValueError(f"sample time {t_ns} ns is before the last one ({self._t[-1]} ns)")
        self._t.append(t_ns)
        self._u.append(u)
        if len(self._t) > self._keep:
            del self._t[0]
            del self._u[0]

    def trim(self, t_ns: int) -> None:
        """Forget the samples that no query at a time ``> t_ns`` needs (keeps at least two)."""
        ts, us = self._t, self._u
        k = 0
        while len(ts) - k > 2 and ts[k + 1] <= t_ns:
            k += 1
        if k:
            del ts[:k]
            del us[:k]

    @property
    def last(self) -> tuple[int, float]:
        return self._t[-1], self._u[-1]

    def _segment(self, t_ns: int) -> int:
        """Index k >= 1 of the segment (t_{k-1}, t_k] holding t_ns, or 0/len for outside."""
        ts = self._t
        k = len(ts) - 1
        while k > 0 and ts[k - 1] >= t_ns:
            k -= 1
        return k

    def value(self, t_ns: float) -> float:
        """``u_m`` at ``t_ns`` (m); linear between samples."""
        ts, us = self._t, self._u
        if t_ns >= ts[-1]:
            return us[-1]
        k = self._segment(t_ns)
        if k == 0:
            return us[0]
        t0, t1 = ts[k - 1], ts[k]
        return us[k - 1] + (us[k] - us[k - 1]) * ((t_ns - t0) / (t1 - t0))

    def half_end(self, t_ns: int, dt_ns: int, n: int) -> tuple[list[float], list[float]]:
        """``u_m`` at ``t + (j + 1/2) dt`` and at ``t + (j + 1) dt`` for ``j < n``: two lists, m.

        The stepping's inputs in one pass.  Times are doubled and kept as integers, so
        every query time is exact however large ``t_ns`` is (wall-clock ns since 1970
        exceed the 2^53 that a float holds exactly), and the fraction within a segment
        is one correctly rounded division of two integers.  Compiled as
        ``damper_ros.core._kernel.half_end`` (the same numbers).
        """
        return _half_end(self._t, self._u, t_ns, dt_ns, n)

    def slope(self, t_ns: float) -> float:
        """``d u_m / dt`` of the segment holding ``t_ns`` (m/s)."""
        ts, us = self._t, self._u
        if t_ns > ts[-1] or len(ts) < 2:
            return 0.0
        k = self._segment(t_ns)
        if k == 0:
            return 0.0
        return (us[k] - us[k - 1]) / ((ts[k] - ts[k - 1]) * 1e-9)
