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


"""The batch stepper against the scalar one, damper_sim's grid mode, a benchmark smoke run."""

import os
import subprocess
import sys

from damper_ros.core.batch import BatchDamper, compiled_batch_available
from damper_ros.core.cases import CASES
from damper_ros.core.model import Damper
from damper_ros.core.params import ModelParams
from damper_ros.core.simulate import run_function, run_grid
import numpy as np
from processes import repository_env
import pytest
from test_sim_cli import sim

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

SETS = [
    ModelParams(),
    ModelParams(r_u=1e-3, r_l=1e-3, rho=835.0),
    ModelParams(K_u=30000.0, M_l=0.1),
    ModelParams(u_u0=1e-4, u_l0=-1.1e-4),
    ModelParams(rho=0.0, C_d=0.9, n_u=3),
    ModelParams(R_u1=0.003, t_l0=0.0005, C_m_max=5e5),
]


def test_batch_equals_scalar_per_damper():
    """Each damper of a batch (own parameters, own input) equals the scalar stepper, to 1e-12."""
    c = CASES[2]
    dt = 1e-4
    amp = np.array([1.0, 0.7, 1.2, 0.3, 0.9, 0.05])
    b = BatchDamper(SETS, u_m0=0.0)
    ds = [Damper(p) for p in SETS]
    F_b, F_s = [], []
    for n in range(4000):
        uh, ue, v = (
            amp * c.u_m((n + 0.5) * dt),
            amp * c.u_m((n + 1) * dt),
            amp * c.v_m((n + 1) * dt),
        )
        F_b.append(b.step(uh, ue, v).copy())
        row = []
        for j, d in enumerate(ds):
            _, f = d.advance_with_forces([uh[j]], [ue[j]], [v[j]])
            row.append(f[0])
        F_s.append(row)
    F_b, F_s = np.array(F_b), np.array(F_s)
    scale = np.maximum(np.max(np.abs(F_s), axis=0), 1.0)
    assert np.max(np.abs(F_b - F_s) / scale) <= 1e-12
    for j, d in enumerate(ds):
        assert b.U_u[j] == pytest.approx(d.U_u, rel=1e-12, abs=1e-15)
        assert b.V_l[j] == pytest.approx(d.V_l, rel=1e-9, abs=1e-12)
        for key, counts in b.proj.items():
            assert counts[j] == d.proj_counts[key], (j, key)
        res_u, res_l = b.residuals()
        assert res_u[j] == pytest.approx(d.ledger_u.residual, rel=1e-9, abs=1e-9)
    assert sum(int(v.sum()) for v in b.proj.values()) > 1000  # projections were exercised


BATCH_BACKENDS = [
    'numpy',
    pytest.param(
        'c',
        marks=pytest.mark.skipif(
            not compiled_batch_available() and os.environ.get('DAMPER_ROS_REQUIRE_KERNEL') != '1',
            reason='the compiled batch loop is not built (no C compiler)',
        ),
    ),
]


@pytest.mark.parametrize('backend', BATCH_BACKENDS)
def test_batch_run_equals_scalar_per_damper(backend):
    """``run`` (compiled or numpy): forces, states, counts and ledgers of the scalar stepper."""
    c = CASES[2]
    dt, steps, every = 1e-4, 4000, 7
    amp = np.array([1.0, 0.7, 1.2, 0.3, 0.9, 0.05])
    k = np.arange(steps)[:, None]
    uh, ue, v = (
        amp * np.vectorize(c.u_m)((k + 0.5) * dt),
        amp * np.vectorize(c.u_m)((k + 1) * dt),
        amp * np.vectorize(c.v_m)((k + 1) * dt),
    )
    b = BatchDamper(SETS, backend=backend)
    assert b.backend == backend
    half = 2100  # two calls: the state carries over from one to the next
    F1, E1 = b.run(uh[:half], ue[:half], v[:half], every=every, ledger=True, work_out=True)
    F2, E2 = b.run(uh[half:], ue[half:], v[half:], every=every, ledger=True, work_out=True)
    assert b.n == steps
    F_b = np.vstack([F1, F2])
    for j, p in enumerate(SETS):
        d = Damper(p)
        F_s, W = [], 0.0
        for m, rows in enumerate((slice(0, half), slice(half, steps))):
            _, f = d.advance_with_forces(list(uh[rows, j]), list(ue[rows, j]), list(v[rows, j]))
            F_s += [f[i] for i in range(every - 1, len(f), every)]
            W_rows = np.cumsum(np.array(f) * v[rows, j] * dt) + W
            W = W_rows[-1]
            E = (E1, E2)[m][:, j]
            np.testing.assert_allclose(E, W_rows[every - 1::every], rtol=1e-9, atol=1e-12)
        scale = max(np.max(np.abs(F_s)), 1.0)
        assert np.max(np.abs(F_b[:, j] - np.array(F_s))) / scale <= 1e-12
        assert b.U_u[j] == pytest.approx(d.U_u, rel=1e-12, abs=1e-15)
        assert b.V_l[j] == pytest.approx(d.V_l, rel=1e-9, abs=1e-12)
        assert b.E_d[j] == pytest.approx(W, rel=1e-9)
        assert b.lock_steps[j] == d.lock_steps
        for key, counts in b.proj.items():
            assert counts[j] == d.proj_counts[key], (j, key)
        res_u, _ = b.residuals()
        assert res_u[j] == pytest.approx(d.ledger_u.residual, rel=1e-9, abs=1e-9)
    assert sum(int(x.sum()) for x in b.proj.values()) > 1000  # projections were exercised


def test_batch_run_refuses_bad_shapes():
    b = BatchDamper(SETS[:2])
    with pytest.raises(ValueError, match=r'shape \(steps, 2\)'):
        b.run(np.zeros((5, 3)), np.zeros((5, 3)), np.zeros((5, 3)))
    with pytest.raises(ValueError, match='every'):
        b.run(np.zeros((5, 2)), np.zeros((5, 2)), np.zeros((5, 2)), every=0)


def test_batch_refuses_mixed_dt():
    with pytest.raises(ValueError, match='share one dt'):
        BatchDamper([ModelParams(), ModelParams(dt=2e-4)])


@pytest.mark.slow
def test_grid_rows_equal_scalar_runs():
    c = CASES[3]
    params = [ModelParams().replace(**c.initial, r_u=r, r_l=r) for r in (1e-4, 1e-3)]
    grid = run_grid(params, c.u_m, c.v_m, 2.0, every=10)
    for i, p in enumerate(params):
        ref = run_function(p, c.u_m, c.v_m, 2.0)
        F_ref = ref['F_d'][::10]
        np.testing.assert_allclose(grid.F[:, i], F_ref, rtol=1e-12, atol=1e-9)
        assert grid.summary['proj_u_closed'][i] == np.count_nonzero(ref['proj_u'] == -1)
        assert grid.summary['max_abs_res_minus_P'][i] <= 1e-9 * max(
            grid.summary['E_u_max'][i], 1.0
        )


@pytest.mark.slow
def test_damper_sim_grid_command(tmp_path):
    out = tmp_path / 'grid.csv'
    grid = ('--grid', 'r_u=1e-4,1e-3', '--grid', 'rho=0.835,835.0')
    r = sim('--case', '3', *grid, '--out', str(out))
    assert r.returncode == 0, r.stderr
    rows = np.loadtxt(out, delimiter=',', skiprows=1)
    assert rows.shape == (4, 2 + 10)
    assert open(out).readline().startswith('r_u,rho,F_min,F_max')
    bad = sim('--case', '3', '--grid', 'r_u=1e-4,-1.0')
    assert bad.returncode == 2 and "'r_u' = -1.0 is out of range" in bad.stderr


@pytest.mark.slow
def test_benchmark_smoke(tmp_path):
    """The benchmark command runs (tiny sizes, model section); it asserts no speed."""
    out = tmp_path / 'BENCH.md'
    r = subprocess.run(
        [
            sys.executable,
            '-m',
            'benchmarks.bench',
            '--quick',
            '--only',
            'model',
            '--out',
            str(out),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=repository_env(),
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    text = out.read_text()
    assert 'Full model step' in text and 'plain Python step (peer)' in text and 'machine:' in text


def test_benchmark_hil_choice_refuses_an_unknown_row_in_one_line():
    """``--hil-row`` names a row of the hil table; a typo is a usage error, not a traceback."""
    r = subprocess.run(
        [sys.executable, '-m', 'benchmarks.bench', '--only', 'hil', '--hil-row', 'clock, 1 kHz'],
        capture_output=True, text=True, cwd=ROOT, env=repository_env(), timeout=120,
    )
    assert r.returncode == 2 and 'Traceback' not in r.stderr, r.stderr
    assert "--hil-row 'clock, 1 kHz': no such row; the rows are 'clock, timer, 1 kHz'" in r.stderr
    r = subprocess.run(
        [sys.executable, '-m', 'benchmarks.bench', '--only', 'hil', '--hil-reps', '0'],
        capture_output=True, text=True, cwd=ROOT, env=repository_env(), timeout=120,
    )
    assert r.returncode == 2 and '--hil-reps 0: at least 1' in r.stderr, r.stderr


def test_a_timer_run_in_which_the_rig_stalled_is_judged_as_the_stalling_rig_row():
    """The hil verdict: a timer-mode rig stall beyond the stale bound needs a report."""
    from benchmarks.hil import _hil_verdict, RIG_STALL_S

    run = {'max': 0.07, 'p999': 0.07, 'first_s': 0.005, 'period_s': 0.001, 'ticks': 1.0,
           'forces': 3000, 'accepted': 3000, 'samples': 3000, 'ratio': 0.98, 'reported': True,
           'rig_delay_s': 0.002}
    assert _hil_verdict('gates', run, timer=True) == (False, 'gates')  # a rig on schedule
    stalled = dict(run, rig_delay_s=RIG_STALL_S + 0.2)
    assert _hil_verdict('gates', stalled, timer=True) == (True, 'reported, in range')
    assert not _hil_verdict('gates', dict(stalled, reported=False), timer=True)[0]
    assert not _hil_verdict('gates', dict(stalled, ratio=1.2), timer=True)[0]
    # input mode steps through the backlog: the gates still hold
    assert _hil_verdict('gates', stalled, timer=False) == (False, 'gates')
