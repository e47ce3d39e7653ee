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
from dataclasses import dataclass
from typing import NamedTuple

from .params import ModelParams

__all__ = [
    "SubPistonCoefficients",
    "ChannelGeometry",
    "DamperCoefficients",
    "subpiston_coefficients",
    "phi",
    "midpoint_step",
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
    return DamperCoefficients(
        upper=SubPistonCoefficients(p.M_u, p.K_u, C_u, Ct_u),
        lower=SubPistonCoefficients(p.M_l, p.K_l, C_l, Ct_l),
        ch_u=_channel(p.n_u, p.R_u0, p.R_u1, p.t_u0, p.mu, p.L_m),
        ch_l=_channel(p.n_l, p.R_l0, p.R_l1, p.t_l0, p.mu, p.L_m),
        A_m=p.A_m,
        k_dyn=p.rho * p.A_m**3 / (2.0 * p.C_d**2),  # (2.10)
        S_lock=p.A_m**2 / p.C_m_max,
        dt=p.dt_ns * 1e-9,
    )


def _phi_over_t3(ch: ChannelGeometry, t: float) -> float:
    """``phi / t^3`` of (2.5), 1/(Pa s): finite for every ``t`` in the domain, ``t = 0`` included."""
    return ch.g / math.log1p(2.0 * (ch.R1 - ch.R0) / (2.0 * ch.R0 - t))


def phi(ch: ChannelGeometry, t: float) -> float:
    """Conductance of one tapered channel with gap ``t``, (2.5), m^3/(Pa s).

    ``phi = pi (R1 - R0) t^3 / (6 mu L_m log(2 (R1 - R0)/(2 R0 - t) + 1))``,
    evaluated with ``log1p``; finite on ``0 <= t <= min(R0, R1)`` and 0 at ``t = 0``.
    """
    return _phi_over_t3(ch, t) * t * t * t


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
        self.first_proj_step: dict[tuple[str, int], int] = {}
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

    # -- one step ---------------------------------------------------------------
    def _project(self, ch: ChannelGeometry, U: float) -> tuple[float, int]:
        rel = U - self.u_m
        if rel < ch.rel_lo:
            return self.u_m + ch.rel_lo, ch.code_lo
        if rel > ch.rel_hi:
            return self.u_m + ch.rel_hi, ch.code_hi
        return U, PROJ_NONE

    def _advance(self, sp: SubPistonCoefficients, ch: ChannelGeometry, led: Ledger,
                 U: float, V: float, f_half: float, side: str) -> tuple[float, float, int]:
        dt = self.coef.dt
        U1, V1, Vbar = midpoint_step(U, V, f_half, sp.M, sp.K, sp.C, sp.Ct, dt)  # (3.4)
        led.D += (sp.C * Vbar * Vbar + sp.Ct * abs(Vbar) ** 3) * dt  # (3.5), J
        led.W += Vbar * f_half * dt  # (3.5), J
        Up, code = self._project(ch, U1)  # (4.1) on the whole gap domain
        if code:
            led.P += 0.5 * sp.K * (Up * Up - U1 * U1)  # J, the energy the projection adds
            key = (side, code)
            self.proj_counts[key] += 1
            self.first_proj_step.setdefault(key, self.n + 1)
        led.E = 0.5 * sp.M * V1 * V1 + 0.5 * sp.K * Up * Up  # (3.5), J
        return Up, V1, code

    def step(self, u_half: float, u_end: float) -> StepReport:
        """Advance both sub-pistons by ``dt``.

        ``u_half``, ``u_end``: main-piston displacement (m) at ``t_n + dt/2``
        (enters as ``f_{n+1/2} = K u_m``) and at ``t_{n+1}`` (the projection
        bound and the gaps of the new state).
        """
        c = self.coef
        self.u_m = u_end
        self.U_u, self.V_u, pu = self._advance(c.upper, c.ch_u, self.ledger_u, self.U_u, self.V_u,
                                               c.upper.K * u_half, "u")
        self.U_l, self.V_l, pl = self._advance(c.lower, c.ch_l, self.ledger_l, self.U_l, self.V_l,
                                               c.lower.K * u_half, "l")
        self.n += 1
        locked = self._update_main()
        if locked:
            self.lock_steps += 1
        return StepReport(pu, pl, locked)

    # -- the main piston, (2.9)-(2.12) -----------------------------------------
    def _update_main(self) -> bool:
        """Main-piston coefficients at the current gaps; returns the lock state.

        ``C_m = A_m^2 / S`` with ``S = n_u phi_u + n_l phi_l`` (2.10).  When
        both channels are (nearly) closed, ``S`` falls below ``S_lock =
        A_m^2 / C_m_max``: the damper is hydraulically locked, ``S`` is held at
        ``S_lock`` (so ``C_m = C_m_max``, continuous) and the lock is reported.
        ``C~_m`` is kept for both flow directions (exit areas (2.12)).
        """
        c = self.coef
        cu, cl = c.ch_u, c.ch_l
        # gaps, clamped against rounding only (the projection keeps them in the domain)
        tu = min(max(cu.gap(self.U_u - self.u_m), 0.0), cu.t_max)
        tl = min(max(cl.gap(self.U_l - self.u_m), 0.0), cl.t_max)
        gu = _phi_over_t3(cu, tu)  # (2.5)
        gl = _phi_over_t3(cl, tl)
        ph_u = gu * tu * tu * tu  # (2.5), m^3/(Pa s)
        ph_l = gl * tl * tl * tl
        S = cu.n * ph_u + cl.n * ph_l  # m^3/(Pa s)
        locked = S <= c.S_lock
        if locked:
            S = c.S_lock
        self.C_m = c.A_m * c.A_m / S  # (2.10), N s/m
        inv_S3 = 1.0 / (S * S * S)
        # (2.11): n/a^2 (phi/S)^3 = n (phi/a)^2 phi / S^3; exits low (R_0) for V_m >= 0, high (R_1) else
        qu_pos = _phi_over_exit(tu, cu.R0, gu)
        ql_pos = _phi_over_exit(tl, cl.R0, gl)
        qu_neg = _phi_over_exit(tu, cu.R1, gu)
        ql_neg = _phi_over_exit(tl, cl.R1, gl)
        self.Ct_m_pos = c.k_dyn * (cu.n * qu_pos * qu_pos * ph_u + cl.n * ql_pos * ql_pos * ph_l) * inv_S3
        self.Ct_m_neg = c.k_dyn * (cu.n * qu_neg * qu_neg * ph_u + cl.n * ql_neg * ql_neg * ph_l) * inv_S3
        self.locked = locked
        return locked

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

    # -- reporting ----------------------------------------------------------------
    def energies(self) -> tuple[float, float]:
        """``(E_u, E_l)`` of (3.5), J."""
        return self.ledger_u.E, self.ledger_l.E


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

    def slope(self, t_ns: float) -> float:
        """``d u_m / dt`` of the segment holding ``t_ns`` (m/s)."""
        ts, us = self._t, self._u
        if t_ns > ts[-1] or len(ts) < 2:
            return 0.0
        k = self._segment(t_ns)
        if k == 0:
            return 0.0
        return (us[k] - us[k - 1]) / ((ts[k] - ts[k - 1]) * 1e-9)
