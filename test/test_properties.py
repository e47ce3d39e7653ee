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


"""Property tests: random valid parameters and bounded inputs keep the model in its domain."""

import math

from damper_ros.core.model import Damper
from damper_ros.core.params import MODEL_SPECS, ModelParams
from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st

pos = lambda lo, hi: st.floats(lo, hi, allow_nan=False, allow_infinity=False)  # noqa: E731


@st.composite
def valid_params(draw):
    R_u0 = draw(pos(5e-4, 3e-3))
    R_u1 = R_u0 * draw(pos(1.01, 2.0))
    R_l0 = draw(pos(5e-4, 3e-3))
    R_l1 = R_l0 * draw(pos(0.5, 0.99))
    t_u0 = min(R_u0, R_u1) * draw(pos(0.01, 1.0))
    t_l0 = min(R_l0, R_l1) * draw(pos(0.01, 1.0))
    return ModelParams(
        rho=draw(st.sampled_from([0.0, 0.835, 835.0])),
        mu=draw(pos(1e-3, 0.5)),
        C_d=draw(pos(0.5, 1.0)),
        L_m=draw(pos(2e-3, 0.05)),
        A_m=draw(pos(1e-4, 5e-3)),
        n_u=draw(st.integers(1, 8)),
        n_l=draw(st.integers(1, 8)),
        R_u0=R_u0,
        R_u1=R_u1,
        R_l0=R_l0,
        R_l1=R_l1,
        t_u0=t_u0,
        t_l0=t_l0,
        M_u=draw(pos(1e-3, 1.0)),
        K_u=draw(pos(1e2, 1e6)),
        A_u=draw(pos(1e-4, 5e-3)),
        L_u=draw(pos(1e-4, 1e-2)),
        r_u=draw(pos(5e-5, 2e-3)),
        n_s_u=draw(st.integers(1, 64)),
        M_l=draw(pos(1e-3, 1.0)),
        K_l=draw(pos(1e2, 1e6)),
        A_l=draw(pos(1e-4, 5e-3)),
        L_l=draw(pos(1e-4, 1e-2)),
        r_l=draw(pos(5e-5, 2e-3)),
        n_s_l=draw(st.integers(1, 64)),
        dt=draw(st.sampled_from([1e-5, 1e-4, 1e-3])),
    )


inputs = st.lists(pos(-0.3, 0.3), min_size=2, max_size=40)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(p=valid_params(), knots=inputs, steps_per_knot=st.integers(1, 30))
def test_random_parameters_and_inputs_stay_finite_and_in_domain(p, knots, steps_per_knot):
    d = Damper(p, knots[0])
    u_prev = knots[0]
    n_steps, U_max = 0, max(abs(d.U_u), abs(d.U_l))
    for u_next in knots[1:]:
        for j in range(steps_per_knot):
            a, b = j / steps_per_knot, (j + 1) / steps_per_knot
            u_half = u_prev + (u_next - u_prev) * 0.5 * (a + b)
            u_end = u_prev + (u_next - u_prev) * b
            d.step(u_half, u_end)
            v_m = (u_next - u_prev) / (steps_per_knot * p.dt)
            F = d.force(v_m)
            state = (
                F,
                d.U_u,
                d.V_u,
                d.U_l,
                d.V_l,
                d.C_m,
                d.Ct_m_pos,
                d.Ct_m_neg,
                d.ledger_u.E,
                d.ledger_l.E,
                d.ledger_u.residual,
                d.ledger_l.residual,
            )
            assert all(map(math.isfinite, state)), state
            n_steps, U_max = n_steps + 1, max(U_max, abs(d.U_u), abs(d.U_l))
            for ch, U in ((d.coef.ch_u, d.U_u), (d.coef.ch_l, d.U_l)):
                gap = ch.t0 + (ch.R1 - ch.R0) / p.L_m * (U - d.u_m)  # (2.12), typed again
                tol = 1e-12 * ch.t_max + 1e-15 * abs(U) / p.L_m
                assert -tol <= gap <= ch.t_max + tol
        u_prev = u_next
    # the ledger: residual = projection defects, within rounding.  Its terms are energies
    # of absolute displacements (K U^2 / 2), so the rounding of n sums scales with that,
    # not with the final totals (which may cancel to far less).
    for led, K in ((d.ledger_u, p.K_u), (d.ledger_l, p.K_l)):
        scale = max(abs(led.E0), abs(led.E), abs(led.D), abs(led.W), abs(led.P), 1e-30)
        rounding = 16 * n_steps * 2.2e-16 * K * U_max * U_max
        assert abs(led.residual - led.P) <= 1e-9 * scale + rounding


def _bad_value(spec, kind):
    if kind == 'below':
        return (
            spec.lo
            if spec.lo_open
            else (spec.lo - max(1.0, abs(spec.lo)) if spec.kind is float else spec.lo - 1)
        )
    return spec.hi if spec.hi_open else (spec.hi * 2 + 1 if spec.kind is float else spec.hi + 1)


@settings(max_examples=200, deadline=None)
@given(
    spec=st.sampled_from([s for s in MODEL_SPECS if s.kind is not str]),
    kind=st.sampled_from(['below', 'above', 'nan', 'type']),
)
def test_every_validation_rule_refuses_its_bad_value(spec, kind):
    if kind == 'below' and math.isinf(spec.lo):
        return
    if kind == 'above' and math.isinf(spec.hi):
        return
    if kind == 'nan':
        if spec.kind is not float:
            return
        value = math.nan
    elif kind == 'type':
        value = '1.0' if spec.kind is float else 1.5
    else:
        value = _bad_value(spec, kind)
    try:
        ModelParams().replace(**{spec.name: value})
    except ValueError as exc:
        text = str(exc)
        assert f"'{spec.name}'" in text and repr(value) in text and spec.range_text() in text, text
    else:
        raise AssertionError(f'{spec.name} = {value!r} accepted')


@st.composite
def hostile_input(draw):
    """Return u_m on the dt grid from holds, steps, spikes, oscillation, ramps and limits."""
    n_seg = draw(st.integers(1, 6))
    u = [draw(pos(-2.0, 2.0))]
    for _ in range(n_seg):
        kind = draw(st.sampled_from(['hold', 'step', 'spike', 'oscillation', 'ramp', 'limit']))
        n = draw(st.integers(1, 400))
        last = u[-1]
        if kind == 'hold':
            seg = [last] * n
        elif kind == 'step':
            seg = [draw(pos(-2.0, 2.0))] * n
        elif kind == 'spike':
            seg = [draw(pos(-2.0, 2.0))] + [last] * n
        elif kind == 'oscillation':  # up to the Nyquist rate of the step
            amp, period = draw(pos(1e-6, 0.5)), draw(st.integers(2, 40))
            seg = [last + amp * math.sin(2 * math.pi * k / period) for k in range(n)]
        elif kind == 'ramp':
            target = draw(pos(-2.0, 2.0))
            seg = [last + (target - last) * (k + 1) / n for k in range(n)]
        else:
            seg = [draw(st.sampled_from([-2.0, 2.0, 1e-300, -1e-300, 0.0]))] * n
        u += seg
    return u


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(p=valid_params(), u=hostile_input())
def test_hostile_inputs_keep_the_model_finite_in_domain_and_the_ledger_consistent(p, u):
    d = Damper(p, u[0])
    dt = p.dt
    uh = [0.5 * (a + b) for a, b in zip(u, u[1:])]
    ue = u[1:]
    ve = [(b - a) / dt for a, b in zip(u, u[1:])]  # up to 4e4 m/s on a 2 m step at dt = 1e-4
    _, forces = d.advance_with_forces(uh, ue, ve)
    assert all(map(math.isfinite, forces))
    state = (d.U_u, d.V_u, d.U_l, d.V_l, d.C_m, d.Ct_m_pos, d.Ct_m_neg, d.ledger_u.E, d.ledger_l.E)
    assert all(map(math.isfinite, state)), state
    for ch, U in ((d.coef.ch_u, d.U_u), (d.coef.ch_l, d.U_l)):
        gap = ch.t0 + (ch.R1 - ch.R0) / p.L_m * (U - d.u_m)
        tol = 1e-12 * ch.t_max + 1e-15 * abs(U) / p.L_m
        assert -tol <= gap <= ch.t_max + tol
    u_max = max(map(abs, u))
    for led, K, ch in ((d.ledger_u, p.K_u, d.coef.ch_u), (d.ledger_l, p.K_l, d.coef.ch_l)):
        scale = max(abs(led.E0), abs(led.E), abs(led.D), abs(led.W), abs(led.P), 1e-30)
        U_max = u_max + p.L_m * ch.t_max / abs(ch.R1 - ch.R0)  # |U| inside the gap domain (2.12)
        rounding = 16 * len(ue) * 2.2e-16 * K * U_max * U_max  # as in the test above
        assert abs(led.residual - led.P) <= 1e-9 * scale + rounding
