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
The model core against the paper: Theorem 1, the coefficients, the energy law, convergence.

Independent computations are typed here from the paper's printed formulas,
not taken from damper_ros.model.
"""

import math

from damper_ros.core.cases import CASES
from damper_ros.core.inputs import PiecewiseLinearInput
from damper_ros.core.model import (
    coefficients,
    Damper,
    integrate_subpiston,
    midpoint_step,
    phi,
    PROJ_CLOSED,
    PROJ_OPEN,
)
from damper_ros.core.params import ModelParams
from damper_ros.core.simulate import run_function, run_samples
import numpy as np
import pytest

TABLE1 = ModelParams()
A = 0.0465**2 * math.pi / 4  # Table 1, m^2
# The misprint hypothesis of docs/MODEL.md: tube radius 1 mm, real oil density; no projection in
# Case 3.
SOFT = {'r_u': 1e-3, 'r_l': 1e-3, 'rho': 835.0}


# ---------------------------------------------------------------------------
# Theorem 1: the closed-form step solves (3.4)
# ---------------------------------------------------------------------------


def scheme_residuals(U, V, U1, V1, f, M, K, C, Ct, dt):
    """Both equations of (3.4), as printed, each scaled by its largest term."""
    Vb = 0.5 * (V1 + V)
    r1 = (U1 - U) / dt - Vb
    terms = [M * (V1 - V) / dt, C * Vb, Ct * abs(Vb) * Vb, K * 0.5 * (U1 + U), f]
    r2 = terms[0] + terms[1] + terms[2] + terms[3] - terms[4]
    return abs(r1) / max(abs(Vb), abs(U) / dt, abs(U1) / dt, 1e-300), abs(r2) / max(
        map(abs, terms)
    )


@pytest.mark.parametrize('Ct', [0.0, 16516.12, 1e9])
def test_theorem1_step_solves_scheme(Ct):
    rng = np.random.default_rng(1)
    sp = coefficients(TABLE1).upper
    for _ in range(2000):
        U, V = rng.normal(0, 1e-2), rng.normal(0, 1.0)
        f = rng.normal(0, 1e3) * 10.0 ** rng.integers(-3, 6)
        dt = 10 ** rng.uniform(-6, -2)
        U1, V1, Vb = midpoint_step(U, V, f, sp.M, sp.K, sp.C, Ct, dt)
        assert Vb == pytest.approx(0.5 * (V + V1), rel=1e-12, abs=1e-15 * abs(V))
        r1, r2 = scheme_residuals(U, V, U1, V1, f, sp.M, sp.K, sp.C, Ct, dt)
        assert r1 < 1e-12 and r2 < 1e-10, (U, V, f, dt, r1, r2)


def test_theorem1_matches_printed_formula():
    """The cancellation-free root equals the paper's alpha/beta form where that one is accurate."""
    sp = coefficients(TABLE1).upper
    dt = 1e-4
    for U, V, f in [(1e-3, 0.1, 10.0), (-2e-3, -0.5, -30.0), (0.0, 0.0, 500.0), (1e-2, 2.0, -1e4)]:
        alpha = (2 * sp.M / dt + sp.K * dt / 2 + sp.C) / sp.Ct
        beta = (sp.K * U - 2 * sp.M / dt * V - f) / sp.Ct
        if beta < 0:
            V1_paper = -alpha + math.sqrt(alpha**2 - 4 * beta) - V
        else:
            V1_paper = alpha - math.sqrt(alpha**2 + 4 * beta) - V
        _, V1, _ = midpoint_step(U, V, f, sp.M, sp.K, sp.C, sp.Ct, dt)
        assert V1 == pytest.approx(V1_paper, rel=1e-6, abs=1e-9)


def test_integrate_subpiston_is_the_scheme():
    sp = coefficients(TABLE1).upper
    f = [sp.K * CASES[3].u_m((n + 0.5) * 1e-4) for n in range(500)]
    Us, Vs = integrate_subpiston(sp.M, sp.K, sp.C, sp.Ct, 1e-4, 1e-4, 0.0, f)
    U, V = 1e-4, 0.0
    for n in range(500):
        U, V, _ = midpoint_step(U, V, f[n], sp.M, sp.K, sp.C, sp.Ct, 1e-4)
        assert Us[n] == pytest.approx(U, rel=1e-14, abs=1e-18) and Vs[n] == pytest.approx(
            V, rel=1e-12, abs=1e-15
        )


def test_theorem1_large_b_and_tiny_Ct_stay_finite():
    sp = coefficients(TABLE1).upper
    for b_scale in (1e12, 1e50):
        U1, V1, Vb = midpoint_step(0.0, 0.0, b_scale, sp.M, sp.K, sp.C, sp.Ct, 1e-4)
        assert math.isfinite(U1) and math.isfinite(V1) and Vb > 0
        r1, r2 = scheme_residuals(0.0, 0.0, U1, V1, b_scale, sp.M, sp.K, sp.C, sp.Ct, 1e-4)
        assert r2 < 1e-10
    # C~ -> 0 reaches the linear root continuously
    lin = midpoint_step(1e-3, 0.2, 50.0, sp.M, sp.K, sp.C, 0.0, 1e-4)
    tiny = midpoint_step(1e-3, 0.2, 50.0, sp.M, sp.K, sp.C, 1e-30, 1e-4)
    assert tiny[1] == pytest.approx(lin[1], rel=1e-14)


# ---------------------------------------------------------------------------
# Coefficients (2.1), (2.5), (2.10)-(2.12) against the printed formulas
# ---------------------------------------------------------------------------


def test_subpiston_coefficients_table1():
    c = coefficients(TABLE1)
    mu, L_s, r, n_s, rho, Cd = 0.0266, 0.001, 0.0002 / 2, 16, 0.835, 0.7
    C_paper = 8 * mu * L_s * A**2 / (n_s * math.pi * r**4)  # (2.7)-(2.8) with n_s
    Ct_paper = rho * A**3 / (2 * Cd**2 * n_s**2 * math.pi**2 * r**4)
    assert C_paper == pytest.approx(1.221e5, rel=1e-3)
    for sp in (c.upper, c.lower):
        assert sp.C == pytest.approx(C_paper, rel=1e-13)
        assert sp.Ct == pytest.approx(Ct_paper, rel=1e-13)
        assert sp.C / sp.K == pytest.approx(4.84, rel=1e-2)  # docs/MODEL.md: lag time ~4.8 s


def phi_paper(R0, R1, t, mu=0.0266, L=0.01):
    """(2.5) exactly as printed."""
    return math.pi * (R1 - R0) * t**3 / (6 * mu * L * math.log(2 * (R1 - R0) / (2 * R0 - t) + 1))


def main_coefficients_paper(t_u, t_l, v_m, p=TABLE1):
    """(2.10)-(2.12) as printed, with the exit areas chosen by the sign of v_m."""
    pu, pl = phi_paper(p.R_u0, p.R_u1, t_u), phi_paper(p.R_l0, p.R_l1, t_l)  # 0 at t = 0
    S = p.n_u * pu + p.n_l * pl
    Cm = p.A_m**2 / S
    if v_m >= 0:
        a_u, a_l = math.pi * t_u * (2 * p.R_u0 - t_u), math.pi * t_l * (2 * p.R_l0 - t_l)
    else:
        a_u, a_l = math.pi * t_u * (2 * p.R_u1 - t_u), math.pi * t_l * (2 * p.R_l1 - t_l)
    term_u = p.n_u / a_u**2 * (pu / S) ** 3 if t_u > 0 else 0.0  # the t -> 0 limit is 0
    term_l = p.n_l / a_l**2 * (pl / S) ** 3 if t_l > 0 else 0.0
    Ctm = p.rho * p.A_m**3 / (2 * p.C_d**2) * (term_u + term_l)
    return Cm, Ctm


def test_main_piston_coefficients_nominal():
    d = Damper(TABLE1)
    Cm, Ctm_pos = main_coefficients_paper(0.00018, 0.00018, +1.0)
    _, Ctm_neg = main_coefficients_paper(0.00018, 0.00018, -1.0)
    assert Cm == pytest.approx(3.08e4, rel=2e-3)
    assert d.C_m == pytest.approx(Cm, rel=1e-12)
    assert d.Ct_m_pos == pytest.approx(Ctm_pos, rel=1e-12)
    assert d.Ct_m_neg == pytest.approx(Ctm_neg, rel=1e-12)
    assert d.Ct_m_pos != d.Ct_m_neg  # direction-dependent exit areas
    # F_d (2.9) at rest sub-pistons: only the main piston acts
    for v in (0.3, -0.3):
        Ctm = Ctm_pos if v >= 0 else Ctm_neg
        assert d.force(v) == pytest.approx(Cm * v + Ctm * abs(v) * v, rel=1e-12)


@pytest.mark.parametrize('t_u,t_l', [(1e-4, 1.5e-3), (1.5e-3, 2e-5), (7e-4, 7e-4)])
def test_main_piston_coefficients_off_nominal(t_u, t_l):
    p = TABLE1
    c = coefficients(p)
    d = Damper(p)
    # place the sub-pistons so that the gaps are t_u, t_l at u_m = 0.37, with some velocities
    d.u_m = 0.37
    d.U_u = d.u_m + (t_u - p.t_u0) / c.ch_u.slope
    d.U_l = d.u_m + (t_l - p.t_l0) / c.ch_l.slope
    d.V_u, d.V_l = 0.01, -0.02
    d._update_main()
    assert d.t_u == pytest.approx(t_u, rel=1e-9) and d.t_l == pytest.approx(t_l, rel=1e-9)
    for v in (0.5, -0.5):
        Cm, Ctm = main_coefficients_paper(t_u, t_l, v)
        F = (
            Cm * v
            + Ctm * abs(v) * v
            + c.upper.C * 0.01
            + c.upper.Ct * 0.01**2
            + c.lower.C * -0.02
            - c.lower.Ct * 0.02**2
        )  # (2.9)
        assert d.force(v) == pytest.approx(F, rel=1e-10)


def test_gap_limit_t_to_zero_is_finite_and_continuous():
    p = TABLE1
    c = coefficients(p)
    assert phi(c.ch_u, 0.0) == 0.0 and phi(c.ch_l, 0.0) == 0.0
    d = Damper(p)
    forces = []
    for t_u in (1e-6, 1e-9, 0.0):
        d.U_u = d.u_m + (t_u - p.t_u0) / c.ch_u.slope
        d._update_main()
        forces.append(d.force(0.4))
        assert not d.locked and all(map(math.isfinite, (d.C_m, d.Ct_m_pos, d.Ct_m_neg)))
    assert forces[2] == pytest.approx(forces[0], rel=1e-6)


def test_hydraulic_lock_is_capped_and_reported():
    p = TABLE1
    c = coefficients(p)
    d = Damper(p)
    d.U_u = d.u_m + c.ch_u.rel_lo  # upper gap 0
    d.U_l = d.u_m + c.ch_l.rel_hi  # lower gap 0 (slope < 0: the upper relative bound closes it)
    assert d.t_u == pytest.approx(0.0, abs=1e-18) and d.t_l == pytest.approx(0.0, abs=1e-18)
    assert d._update_main() is True
    assert d.C_m == pytest.approx(p.C_m_max, rel=1e-12)
    assert math.isfinite(d.force(1.0)) and math.isfinite(d.force(-1.0))
    assert d.force(0.01) == pytest.approx(p.C_m_max * 0.01, rel=1e-9)
    # just above the lock threshold the coefficient is continuous with the cap
    t_lock = (
        c.main.S_lock / (p.n_u * phi(c.ch_u, 1e-4) / 1e-12 + p.n_l * phi(c.ch_l, 1e-4) / 1e-12)
    ) ** (1 / 3)
    for side_gap in (0.999 * t_lock, 1.001 * t_lock):
        d.U_u = d.u_m + (side_gap - p.t_u0) / c.ch_u.slope
        d.U_l = d.u_m + (side_gap - p.t_l0) / c.ch_l.slope
        d._update_main()
        assert d.C_m == pytest.approx(p.C_m_max, rel=3e-2)


def test_lock_counted_while_stepping():
    p = TABLE1
    c = coefficients(p)
    d = Damper(p)
    d.U_u = c.ch_u.rel_lo
    d.U_l = c.ch_l.rel_hi
    d.V_u = -1.0  # pushes the upper gap further closed
    d.V_l = 1.0
    rep = d.step(0.0, 0.0)
    assert rep.locked and d.lock_steps == 1
    assert rep.proj_u == PROJ_CLOSED and rep.proj_l == PROJ_CLOSED


# ---------------------------------------------------------------------------
# The energy law (3.5) and the ledger
# ---------------------------------------------------------------------------


@pytest.mark.parametrize('case,T', [(1, 4.7), (2, 0.26), (3, 6.0)])
def test_energy_law_without_projection(case, T):
    """Soft sub-pistons: Case 3 meets no bound; Cases 1 and 2 until their first projection."""
    c = CASES[case]
    p = TABLE1.replace(**c.initial, **SOFT)
    run = run_function(p, c.u_m, c.v_m, T)
    assert (run['proj_u'] == 0).all() and (run['proj_l'] == 0).all()
    for side in ('u', 'l'):
        E_max = np.max(run[f'E_{side}'])
        assert E_max > 1e-3
        assert np.max(np.abs(run[f'res_{side}'])) <= 1e-9 * E_max
        # the ledger is not trivially zero: dissipation and work both grow large
        assert run[f'D_{side}'][-1] > 1e-3 * E_max and abs(run[f'W_{side}'][-1]) > 1e-3 * E_max


def test_energy_law_table1_before_first_projection():
    c = CASES[3]
    run = run_function(
        TABLE1.replace(**c.initial), c.u_m, c.v_m, 0.17
    )  # (4.1) first acts at 0.18 s
    assert (run['proj_u'] == 0).all() and (run['proj_l'] == 0).all()
    for side in ('u', 'l'):
        assert np.max(np.abs(run[f'res_{side}'])) <= 1e-9 * np.max(run[f'E_{side}'])


def test_energy_residual_equals_projection_defects():
    c = CASES[2]
    run = run_function(TABLE1, c.u_m, c.v_m, c.T)
    for side in ('u', 'l'):
        res, P = run[f'res_{side}'], run.extra[f'P_{side}']
        assert np.max(np.abs(P)) > 1.0  # the projection broke the law visibly
        assert np.max(np.abs(res - P)) <= 1e-9 * np.max(run[f'E_{side}'])


# ---------------------------------------------------------------------------
# Convergence (Theorem 2) and the linear limit
# ---------------------------------------------------------------------------


def _solve(sp, u_m, dt, T, U0, V0):
    U, V = U0, V0
    for n in range(round(T / dt)):
        U, V, _ = midpoint_step(U, V, sp.K * u_m((n + 0.5) * dt), sp.M, sp.K, sp.C, sp.Ct, dt)
    return U, V


def _orders(errors):
    return [math.log2(a / b) for a, b in zip(errors, errors[1:])]


def test_convergence_order_U_table1_case3():
    sp = coefficients(TABLE1).upper
    u_m = CASES[3].u_m
    ref = _solve(sp, u_m, 1.25e-4 / 32, 1.0, 1e-4, 0.0)
    errs = [
        abs(_solve(sp, u_m, dt, 1.0, 1e-4, 0.0)[0] - ref[0])
        for dt in (1e-3, 5e-4, 2.5e-4, 1.25e-4)
    ]
    for order in _orders(errs):
        assert order == pytest.approx(2.0, abs=0.1)


def test_convergence_order_V_consistent_nonstiff():
    """V converges at order 2 for non-stiff parameters (not from Case 3's stiff start)."""
    sp = coefficients(TABLE1.replace(**SOFT)).upper
    u_m = CASES[2].u_m
    ref = _solve(sp, u_m, 1.25e-4 / 32, 1.0, 0.0, 0.0)
    errsU, errsV = [], []
    for dt in (1e-3, 5e-4, 2.5e-4, 1.25e-4):
        U, V = _solve(sp, u_m, dt, 1.0, 0.0, 0.0)
        errsU.append(abs(U - ref[0]))
        errsV.append(abs(V - ref[1]))
    for order in _orders(errsU) + _orders(errsV):
        assert order == pytest.approx(2.0, abs=0.1)


def linear_oscillator_exact(M, C, K, amp, omega, u0, v0, t):
    """Solve M u'' + C u' + K u = K amp (1 - cos(omega t)), u(0)=u0, u'(0)=v0, in closed form."""
    H = K / (M * (1j * omega) ** 2 + C * (1j * omega) + K)
    part = lambda tt: amp - amp * np.real(H * np.exp(1j * omega * tt))  # noqa: E731
    dpart = lambda tt: -amp * np.real(1j * omega * H * np.exp(1j * omega * tt))  # noqa: E731
    disc = np.sqrt(complex(C * C - 4 * M * K))
    l2 = (-C - disc) / (2 * M)
    l1 = K / (M * l2)  # the other root without cancellation (l1 l2 = K/M)
    # c1 + c2 = u0 - part(0); l1 c1 + l2 c2 = v0 - dpart(0)
    a, b = u0 - part(0.0), v0 - dpart(0.0)
    c2 = (b - l1 * a) / (l2 - l1)
    c1 = a - c2
    u = part(t) + np.real(c1 * np.exp(l1 * t) + c2 * np.exp(l2 * t))
    v = dpart(t) + np.real(c1 * l1 * np.exp(l1 * t) + c2 * l2 * np.exp(l2 * t))
    return u, v


@pytest.mark.parametrize(
    'overrides', [{'rho': 0.0}, {'rho': 0.0, 'r_u': 1e-3, 'r_l': 1e-3}], ids=['table1', 'soft']
)
def test_linear_limit_against_closed_form(overrides):
    p = TABLE1.replace(**overrides)
    sp = coefficients(p).upper
    assert sp.Ct == 0.0
    amp, f = 0.1, 0.2
    u_m = lambda t: amp * (1 - math.cos(2 * math.pi * f * t))  # noqa: E731
    T = 2.0
    errs = []
    scale = amp
    for dt in (4e-4, 2e-4, 1e-4):
        U, V = _solve(sp, u_m, dt, T, 1e-4, 0.0)
        u_ex, v_ex = linear_oscillator_exact(sp.M, sp.C, sp.K, amp, 2 * math.pi * f, 1e-4, 0.0, T)
        errs.append(abs(U - u_ex))
        assert abs(U - u_ex) < 1e-6 * scale
        assert abs(V - v_ex) < 1e-4 * max(abs(v_ex), 1e-3)
    for order in _orders(errs):
        assert order == pytest.approx(2.0, abs=0.15)


# ---------------------------------------------------------------------------
# Cases 1-3 with Table 1 as printed: the domain holds, the force is finite
# ---------------------------------------------------------------------------

# The independent computation of docs/MODEL.md: first time each bound is met (s).
FIRST_TIMES = {
    1: {('u', PROJ_CLOSED): 0.35, ('l', PROJ_OPEN): 1.15},
    2: {('u', PROJ_CLOSED): 0.08, ('l', PROJ_OPEN): 0.25},
    3: {('u', PROJ_CLOSED): 0.18, ('l', PROJ_OPEN): 0.58},
}


@pytest.mark.parametrize('case', [1, 2, 3])
def test_cases_table1_domain_and_finite_force(case):
    c = CASES[case]
    p = TABLE1.replace(**c.initial)
    run = run_function(p, c.u_m, c.v_m, c.T)
    assert len(run) == round(c.T / p.dt) + 1
    assert np.isfinite(np.column_stack(list(run.data.values()))).all()
    # gaps recomputed here from U and u_m with (2.12), not read from the model
    for side, R0, R1, t0 in (('u', p.R_u0, p.R_u1, p.t_u0), ('l', p.R_l0, p.R_l1, p.t_l0)):
        gap = t0 + (R1 - R0) / p.L_m * (run[f'u_{side}'] - run['u_m'])
        assert gap.min() >= -1e-15 and gap.max() <= min(R0, R1) + 1e-15
    for (side, code), t_first in FIRST_TIMES[case].items():
        hits = np.flatnonzero(run[f'proj_{side}'] == code)
        assert hits.size > 0
        assert run['t'][hits[0]] == pytest.approx(t_first, abs=0.006)
    assert run.damper.proj_counts[('u', PROJ_CLOSED)] == np.count_nonzero(
        run['proj_u'] == PROJ_CLOSED
    )
    # v_m is the analytic derivative
    assert np.allclose(run['v_m'], [c.v_m(t) for t in run['t']], rtol=0, atol=1e-15)


def test_case2_force_plateau_and_hysteresis():
    """With Table 1 and the whole-domain projection, F_d rises to a plateau (docs/MODEL.md)."""
    c = CASES[2]
    run = run_function(TABLE1, c.u_m, c.v_m, c.T)
    F, v = run['F_d'], run['v_m']
    fast = v > 0.4
    assert F[fast].max() - F[fast].min() < 0.1 * F[fast].max()  # a plateau
    assert np.all(np.sign(F[np.abs(v) > 0.3]) == np.sign(v[np.abs(v) > 0.3]))  # a resistance
    # hysteresis: at the same speed, rising and falling branches differ
    t = run['t']
    up = F[np.argmin(np.abs(v - 0.1) + (t > 1.25) * 10)]
    down = F[np.argmin(np.abs(v - 0.1) + (t < 1.25) * 10 + (t > 2.5) * 10)]
    assert abs(up - down) > 10.0


# ---------------------------------------------------------------------------
# Replay of samples
# ---------------------------------------------------------------------------


def test_replay_of_case_samples_matches_analytic_run_in_U():
    c = CASES[3]
    p = TABLE1.replace(**c.initial)
    t = np.linspace(0.0, 2.0, 20001)  # samples on the dt grid
    run_s = run_samples(p, t, [c.u_m(x) for x in t])
    run_f = run_function(p, c.u_m, c.v_m, 2.0)
    assert len(run_s) == len(run_f)
    # the only input difference: u_m at the half step is linear instead of exact (O(dt^2) f error)
    assert np.max(np.abs(run_s['u_u'] - run_f['u_u'])) < 1e-9
    assert np.allclose(run_s['v_m'][1:], np.diff(run_s['u_m']) / p.dt, rtol=1e-6, atol=1e-9)


def test_piecewise_linear_input_segments():
    track = PiecewiseLinearInput(keep=3)
    track.push(0, 0.0)
    assert track.value(-5) == 0.0 and track.slope(0) == 0.0
    track.push(1_000_000, 1.0)  # 1 ms later, +1 m
    track.push(2_000_000, 1.0)
    assert track.value(500_000) == pytest.approx(0.5)
    assert track.slope(1_000_000) == pytest.approx(1000.0)  # the segment that ends at the sample
    assert track.slope(1_000_001) == pytest.approx(0.0)
    assert track.value(3_000_000) == 1.0 and track.slope(3_000_000) == 0.0
    track.push(3_000_000, 4.0)  # drops the sample at 0
    assert len(track) == 3
    with pytest.raises(ValueError):
        track.push(2_500_000, 0.0)


def test_fused_loop_matches_the_reference_formulas_step_by_step():
    """Damper's loop against midpoint_step, the projection and (2.9)-(2.12) typed here."""
    c = CASES[2]
    p = TABLE1
    co = coefficients(p)
    dt = co.dt
    N = 6000  # 0.6 s: both bounds of both gaps are met
    uh = [c.u_m((n + 0.5) * dt) for n in range(N)]
    ue = [c.u_m((n + 1) * dt) for n in range(N)]
    ve = [c.v_m((n + 1) * dt) for n in range(N)]
    d = Damper(p)
    _, forces = d.advance_with_forces(uh, ue, ve)
    # reference: one sub-piston at a time, plain formulas
    U = {'u': 0.0, 'l': 0.0}
    V = {'u': 0.0, 'l': 0.0}
    F_ref = []
    for n in range(N):
        for side, sp, R0, R1, t0 in (
            ('u', co.upper, p.R_u0, p.R_u1, p.t_u0),
            ('l', co.lower, p.R_l0, p.R_l1, p.t_l0),
        ):
            U1, V1, _ = midpoint_step(U[side], V[side], sp.K * uh[n], sp.M, sp.K, sp.C, sp.Ct, dt)
            gap = t0 + (R1 - R0) / p.L_m * (U1 - ue[n])
            t_max = min(R0, R1)
            if gap < 0 or gap > t_max:  # hold the gap on the bound it crossed
                target = 0.0 if gap < 0 else t_max
                U1 = ue[n] + (target - t0) * p.L_m / (R1 - R0)
            U[side], V[side] = U1, V1
        t_u = min(
            max(p.t_u0 + (p.R_u1 - p.R_u0) / p.L_m * (U['u'] - ue[n]), 0.0), min(p.R_u0, p.R_u1)
        )
        t_l = min(
            max(p.t_l0 + (p.R_l1 - p.R_l0) / p.L_m * (U['l'] - ue[n]), 0.0), min(p.R_l0, p.R_l1)
        )
        Cm, Ctm = main_coefficients_paper(t_u, t_l, ve[n])
        F_ref.append(
            Cm * ve[n]
            + Ctm * abs(ve[n]) * ve[n]
            + co.upper.C * V['u']
            + co.upper.Ct * abs(V['u']) * V['u']
            + co.lower.C * V['l']
            + co.lower.Ct * abs(V['l']) * V['l']
        )
    assert d.U_u == pytest.approx(U['u'], rel=1e-12, abs=1e-15)
    assert d.V_l == pytest.approx(V['l'], rel=1e-9, abs=1e-12)
    F_ref = np.array(F_ref)
    assert np.max(np.abs(np.array(forces) - F_ref)) <= 1e-9 * np.max(np.abs(F_ref))
    assert sum(d.proj_counts.values()) > 1000


def test_piecewise_linear_half_end_equal_value():
    """The stepping's inputs in one pass are value() at every half and end time (exact here)."""
    track = PiecewiseLinearInput(keep=6)
    for k, u in enumerate([0.0, 0.3, -0.1, 0.25, 0.25]):
        track.push(k * 1_000_000, u)
    half, end = track.half_end(200_000, 70_000, 70)  # beyond the last knot too
    assert half == [track.value(200_000 + (j + 0.5) * 70_000) for j in range(70)]
    assert end == [track.value(200_000 + (j + 1) * 70_000) for j in range(70)]


def test_piecewise_linear_trim_keeps_every_later_query():
    track = PiecewiseLinearInput(keep=100)
    for k, u in enumerate([0.0, 0.3, -0.1, 0.25, 0.25, 0.4]):
        track.push(k * 1_000_000, u)
    later = [2_500_000 + j * 37_000 for j in range(80)]
    before = ([track.value(t) for t in later], [track.slope(t) for t in later])
    track.trim(2_500_000)
    assert len(track) == 4  # the knots at 0 and 1 ms are no longer needed; the one at 2 ms is
    assert ([track.value(t) for t in later], [track.slope(t) for t in later]) == before
    track.trim(10_000_000)
    assert len(track) == 2 and track.last == (5_000_000, 0.4)


@pytest.mark.parametrize('step_s', [1e-3, 1e-4])
def test_force_follows_the_sign_of_the_last_step_while_held(step_s):
    """
    A +-1 mm square wave sampled at 1 kHz (the latency benchmark's input), Table 1.

    On the step's segment F_d is thousands of N of the step's sign; while the value is
    then held it keeps a residual of that sign (tens of N, decaying slowly), also after
    a step that comes as a slow line (a 30 ms gap in the samples), and also when the
    step's segment is a single dt (``step_s`` = 1e-4: samples that arrived close
    together).  The benchmark's answer criterion, "the first force of the step's
    sign", rests on this.
    """
    t, u = [0.0], [0.0]
    value = 0.0
    steps = []  # (time of the step's sample, sign)
    for k in range(12):
        sign = 1.0 if k % 2 == 0 else -1.0
        gap = 0.030 if k == 7 else step_s  # one step after a gap: a 30 ms line
        value = 0.001 * sign
        t.append(t[-1] + gap)
        u.append(value)
        steps.append((t[-1], sign))
        for _ in range(5):  # held for 5 ms
            t.append(t[-1] + 0.001)
            u.append(value)
    run = run_samples(ModelParams(), t, u)
    time_s, F = run['t'], run['F_d']
    for k, (t_step, sign) in enumerate(steps):
        t_next = (
            steps[k + 1][0] - (0.030 if k + 1 == 7 else step_s)
            if k + 1 < len(steps)
            else time_s[-1]
        )
        on_step = (time_s > t_step - step_s + 1e-9) & (time_s <= t_step + 1e-9)
        held = (time_s > t_step + 1e-9) & (time_s <= t_next + 1e-9)
        if k != 7:
            assert np.max(F[on_step] * sign) > 1000.0  # the step's segment
        assert np.all(F[held] * sign > 1.0), (k, np.min(F[held] * sign))


def test_a_restored_snapshot_steps_on_as_if_nothing_had_come_since():
    """Damper and DamperBank: snapshot, step elsewhere, restore: the same doubles as before."""
    from damper_ros.core.bank import DamperBank  # noqa: PLC0415

    u = np.array([CASES[2].u_m(k * 1e-4) for k in range(2001)])
    half, end = (u[:-1] + u[1:]) / 2, u[1:]
    d = Damper(ModelParams())
    bank = DamperBank([ModelParams(), ModelParams(rho=835.0)])
    d.advance(half[:1000], end[:1000])
    rows = lambda a: np.repeat(a[:, None], 2, axis=1)  # noqa: E731
    bank.advance(rows(half[:1000]), rows(end[:1000]), np.zeros(2))
    saved, saved_bank = d.snapshot(), bank.snapshot()
    d.advance(half[1000:], end[1000:])
    bank.advance(rows(half[1000:]), rows(end[1000:]), np.ones(2))
    first = (d.force(0.3), d.ledger_u.residual, d.ledger_l.E, d.n, dict(d.proj_counts))
    first_bank = (bank.force(np.full(2, 0.3)).copy(), bank.energies(), bank.batch.n)
    d.advance(-half[:500], -end[:500])  # somewhere else altogether
    bank.advance(-rows(half[:500]), -rows(end[:500]), np.zeros(2))
    d.restore(saved)
    bank.restore(saved_bank)
    d.advance(half[1000:], end[1000:])
    bank.advance(rows(half[1000:]), rows(end[1000:]), np.ones(2))
    assert (d.force(0.3), d.ledger_u.residual, d.ledger_l.E, d.n, dict(d.proj_counts)) == first
    np.testing.assert_array_equal(bank.force(np.full(2, 0.3)), first_bank[0])
    np.testing.assert_array_equal(bank.energies(), first_bank[1])
    assert bank.batch.n == first_bank[2] and first[0] != 0.0
