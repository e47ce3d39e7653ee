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

"""damper_fit: known parameters recovered from noisy data, within their intervals."""

import subprocess
import sys

from damper_ros.core.dyno import Programme
from damper_ros.core.fit import fit, FitError, peak_model, record_model
from damper_ros.core.model import coefficients, damper_force, main_terms
from damper_ros.core.paramfile import load_parameter_file
from damper_ros.core.params import ModelParams
import numpy as np
import pytest

pytestmark = pytest.mark.slow  # each fit runs hundreds of batches: ~25 s

PROG = Programme.fixed_stroke(0.05, list(np.geomspace(0.05, 1.0, 8)), settle_cycles=2,
                              samples_per_cycle=100)
BASE = ModelParams(rho=835.0)
TRUTH = BASE.replace(C_d=0.75, K_u=28000.0)


def _noisy_peaks(seed):
    clean = peak_model(PROG)([TRUTH])[0]
    return clean * (1 + 0.01 * np.random.default_rng(seed).standard_normal(clean.shape))


@pytest.mark.parametrize('seed', [1, 2])
def test_peak_curve_fit_recovers_known_parameters(seed):
    meas = _noisy_peaks(seed)
    r = fit(BASE, ['C_d', 'K_u'], peak_model(PROG), meas, np.abs(meas))
    for name, lo, v, hi in zip(r.names, r.ci_low, r.values, r.ci_high):
        truth = getattr(TRUTH, name)
        assert lo <= truth <= hi, (name, lo, truth, hi)
        assert abs(v - truth) / truth < 0.02
        assert hi / lo < 1.1  # 1 % noise on 16 peaks pins both down
    assert abs(r.corr[0, 1]) < 0.9  # C_d (fast points) and K_u (slow compression) apart
    assert r.rms == pytest.approx(0.01, rel=0.5)  # the residuals are the noise


def test_the_two_nominal_gaps_are_not_separately_identifiable():
    """t_u0 and t_l0 move the peaks in opposite directions by the same amount."""
    meas = _noisy_peaks(1)
    r = fit(BASE, ['C_d', 'K_u', 't_u0', 't_l0'], peak_model(PROG), meas, np.abs(meas))
    assert abs(r.corr[2, 3]) > 0.99
    assert r.ci_high[2] / r.ci_low[2] > 2.0  # a wide interval is reported, not a false value


A1, A2 = 0.0012, 0.0006  # m: the gaps stay inside their domain (no projection)


def _drive(t):
    """Return the smooth drive of the record tests, 1.3 Hz and 4.1 Hz: u_m (m), V_m (m/s)."""
    w1, w2 = 2 * np.pi * 1.3, 2 * np.pi * 4.1
    return (A1 * np.sin(w1 * t) + A2 * np.sin(w2 * t),
            A1 * w1 * np.cos(w1 * t) + A2 * w2 * np.cos(w2 * t))


def independent_record(p, t):
    """
    F_d at the instants ``t`` of a damper driven by :func:`_drive`, by scipy's Radau.

    Independent of the midpoint scheme and of any interpolation: (3.1) for both sub-pistons
    as an ODE with the drive's exact u_m(t), from rest at u_m(0); F_d (2.9) from the exact
    V_m(t) and the ODE's sub-piston velocities.  The gaps must stay inside their domain
    (no projection), which is checked.
    """
    from scipy.integrate import solve_ivp  # noqa: PLC0415

    c = coefficients(p)
    subs = (c.upper, c.lower)

    def rhs(time, y):
        u_m = _drive(time)[0]
        out = []
        for i, sp in enumerate(subs):
            u, v = y[2 * i], y[2 * i + 1]
            out += [v, (-sp.C * v - sp.Ct * abs(v) * v - sp.K * (u - u_m)) / sp.M]
        return out

    u0 = _drive(0.0)[0]
    y0 = [u0 + p.u_u0, p.v_u0, u0 + p.u_l0, p.v_l0]  # the model's initial state (Table 1)
    sol = solve_ivp(rhs, (0.0, t[-1]), y0, method='Radau', t_eval=t, rtol=1e-10, atol=1e-13)
    assert sol.success
    mk, ku, kl = c.main, c.kern_u, c.kern_l
    u_m, v_m = _drive(t)
    F = np.empty(len(t))
    for i in range(len(t)):
        rel_u, rel_l = sol.y[0, i] - u_m[i], sol.y[2, i] - u_m[i]
        assert ku.rel_lo < rel_u < ku.rel_hi and kl.rel_lo < rel_l < kl.rel_hi
        S, Ct_m, _ = main_terms(mk, rel_u, rel_l, v_m[i] >= 0.0)
        F[i] = damper_force(mk.A2 / S, Ct_m, v_m[i], ku, sol.y[1, i], kl, sol.y[3, i])
    return F


def test_record_model_converges_at_third_order_to_an_independent_record():
    """
    The prediction error falls 8x per halved sample spacing: V_m is the spline's derivative.

    (0.15 % of the peak force at 100 Hz, 2e-6 at 1 kHz; the replay's rule, linear between
    samples, is first order: 0.7 % off at 1 kHz.)
    """
    errors = []
    for rate in (100.0, 200.0, 400.0):
        t = np.arange(0, round(2.0 * rate) + 1) / rate
        F = independent_record(TRUTH, t)
        pred = record_model(t, _drive(t)[0], TRUTH.dt)([TRUTH])[0]
        errors.append(np.max(np.abs(pred - F[1:])) / np.max(np.abs(F)))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 2.7), (errors, orders)


def test_record_fit_of_an_independent_record_holds_the_truth():
    """
    An independent record (1 kHz, 6 s, 1 % noise on F_d): the 95 % intervals hold the truth.

    Six noise draws: each parameter's interval holds the true value at least five times (an
    honest 95 % interval fails that with probability 0.03), and the fit of the noise-free
    record is within a tenth of the interval of the truth (the slope of the segment before
    each sample puts C_d 0.07 % off here, a third of its interval).
    """
    t = np.arange(0, 6001) * 1e-3
    u = _drive(t)[0]
    F = independent_record(TRUTH, t)
    model = record_model(t, u, BASE.dt)
    rms = np.sqrt(np.mean(F ** 2))
    scale = np.full(len(F) - 1, rms)
    clean = fit(BASE, ['C_d', 'K_u'], model, F[1:], scale)
    truth = np.array([getattr(TRUTH, n) for n in clean.names])
    covered = np.zeros(2, dtype=int)
    for seed in range(6):
        F_meas = F + 0.01 * rms * np.random.default_rng(seed).standard_normal(F.shape)
        r = fit(BASE, ['C_d', 'K_u'], model, F_meas[1:], scale)
        covered += (r.ci_low <= truth) & (truth <= r.ci_high)
        half = (r.ci_high - r.ci_low) / 2
        assert np.all(np.abs(clean.values - truth) < 0.1 * half), (clean.values, half)
    assert np.all(covered >= 5), covered


def test_fit_refuses_what_it_cannot_fit():
    with pytest.raises(FitError, match="unknown parameter 'nope'"):
        fit(BASE, ['nope'], peak_model(PROG), np.ones(16), np.ones(16))
    with pytest.raises(FitError, match='only positive doubles'):
        fit(BASE, ['n_s_u'], peak_model(PROG), np.ones(16), np.ones(16))
    with pytest.raises(FitError, match='too few'):
        fit(BASE, ['C_d', 'K_u'], peak_model(PROG), np.ones(2), np.ones(2))


@pytest.mark.long
def test_cli_dyno_points_to_a_parameter_file_the_node_loads(tmp_path):
    truth = tmp_path / 'truth.yaml'
    truth.write_text('damper_node:\n  ros__parameters:\n    rho: 835.0\n    C_d: 0.75\n'
                     '    K_u: 28000.0\n')
    prog = tmp_path / 'p.yaml'
    prog.write_text('stroke: 0.05\npeak_velocities: [0.05, 0.1, 0.2, 0.4, 0.7, 1.0]\n'
                    'settle_cycles: 2\nsamples_per_cycle: 100\n')
    out = tmp_path / 'dyno'
    r = subprocess.run([sys.executable, '-m', 'damper_ros.tools.dyno', '--no-progress',
                        '--programme', str(prog), '--params', str(truth), '--out', str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    fitted = tmp_path / 'fitted.yaml'
    start = tmp_path / 'start.yaml'
    start.write_text('damper_node:\n  ros__parameters:\n    rho: 835.0\n    publish_rate: 500.0\n')
    r = subprocess.run([sys.executable, '-m', 'damper_ros.tools.fit', '--no-progress',
                        '--peaks', str(out / 'dyno_points.csv'), '--fit', 'C_d,K_u',
                        '--settle-cycles', '2', '--params', str(start),
                        '--out-params', str(fitted), '--plot', str(tmp_path / 'fit.png')],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert 'correlations' in r.stdout
    values, warnings = load_parameter_file(str(fitted))  # the reader damper_node uses
    assert warnings == []
    assert values['C_d'] == pytest.approx(0.75, rel=1e-3)  # noise-free: exact to the solver
    assert values['K_u'] == pytest.approx(28000.0, rel=1e-3)
    assert values['publish_rate'] == 500.0 and values['rho'] == 835.0  # the rest kept
    ModelParams.from_mapping(values)
    assert (tmp_path / 'fit.png').stat().st_size > 10000


def test_cli_bad_fit_name_exits_2(tmp_path):
    rec = tmp_path / 'r.csv'
    rec.write_text('t,u_m,F_d\n0,0,0\n0.001,0.0001,1\n0.002,0.0002,2\n0.003,0.0003,3\n')
    r = subprocess.run([sys.executable, '-m', 'damper_ros.tools.fit', '--no-progress',
                        '--records', str(rec), '--fit', 'C_d,bogus'],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "unknown parameter 'bogus'" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def _fit_cli(*argv):
    return subprocess.run([sys.executable, '-m', 'damper_ros.tools.fit', '--no-progress', *argv],
                          capture_output=True, text=True, timeout=300)


def _record(tmp_path, rows, name='r.csv'):
    rec = tmp_path / name
    rec.write_text('t,u_m,F_d\n' + ''.join(f'{t!r},{u!r},{f!r}\n' for t, u, f in rows))
    return rec


def test_cli_refuses_records_that_overflow_or_leave_the_rig_naming_the_row(tmp_path):
    """One F_d of 1e200 used to make the RMS scale inf, every residual 0: a false success."""
    ramp = [(k * 1e-3, 1e-4 * k, 10.0 * k) for k in range(600)]
    huge = list(ramp)
    huge[300] = (0.3, 0.03, 1e200)
    r = _fit_cli('--records', str(_record(tmp_path, huge)), '--out-params',
                 str(tmp_path / 'f.yaml'))
    assert r.returncode == 2 and 'row 302: F_d = ' in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / 'f.yaml').exists()
    far = list(ramp)
    far[10] = (0.01, 1e300, 100.0)
    r = _fit_cli('--records', str(_record(tmp_path, far)))
    assert r.returncode == 2 and 'row 12: u_m' in r.stderr and 'Traceback' not in r.stderr
    beyond = list(ramp)
    beyond[10] = (0.01, 5.0, 100.0)  # finite, but beyond max_displacement (2 m)
    r = _fit_cli('--records', str(_record(tmp_path, beyond)))
    assert r.returncode == 2 and 'max_displacement' in r.stderr, r.stderr


def test_cli_a_fit_that_is_no_evidence_says_so_and_writes_nothing(tmp_path):
    """A record the model cannot be at any design: the rod at rest under a steady 50 N."""
    still = [(k * 1e-3, 0.0, 50.0) for k in range(200)]
    out = tmp_path / 'f.yaml'
    r = _fit_cli('--records', str(_record(tmp_path, still)), '--out-params', str(out))
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert 'no parameter moved' in r.stderr and 'not written' in r.stderr
    assert not out.exists()
    r = _fit_cli('--records', str(_record(tmp_path, still)), '--out-params', str(out),
                 '--write-anyway')
    assert r.returncode == 1 and out.exists()


def test_fit_refuses_non_finite_scales_and_predictions():
    with pytest.raises(FitError, match='measurement 1: .*positive finite scale'):
        fit(BASE, ['C_d'], peak_model(PROG), np.ones(16), np.array([1.0, np.inf] + [1.0] * 14))
    with pytest.raises(FitError, match='measurement 0: the model predicts nan'):
        fit(BASE, ['C_d'], lambda designs: np.full((len(designs), 16), np.nan), np.ones(16),
            np.ones(16))
