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
N dampers behind one JointState (damper_ros.core.multistream), without ROS.

The bank runs the single damper's stream policy over N lines on the batch stepper, so the
tests hold it to two independent references: the offline replay of each joint's samples
with that joint's parameters, and one single-damper LiveStepper per joint fed the same
messages (the scalar kernel, the same rules).
"""

import math

from damper_ros.core.bank import BankInput
from damper_ros.core.cases import CASES
from damper_ros.core.inputs import PiecewiseLinearInput
from damper_ros.core.model import Damper
from damper_ros.core.multistream import JOINT_COUNTS, MultiStepper
from damper_ros.core.params import ModelParams, NodeSettings
from damper_ros.core.simulate import run_samples
from damper_ros.core.stream import ERROR, LiveStepper, OK, Verdict
import numpy as np
import pytest

T0 = 1_000_000_000_000
MS = 1_000_000
JOINTS = ('fl', 'fr', 'rl', 'rr')
PARAMS = [ModelParams(), ModelParams(K_u=40000.0, K_l=40000.0, r_u=8.0e-5), ModelParams(),
          ModelParams(K_u=40000.0, K_l=40000.0, r_u=8.0e-5)]


def _signals(n, period_s=1e-3):
    """Four different displacements: Cases 1, 2, 3 and a scaled Case 2, m, shape (n, 4)."""
    cases = [(1, 1.0), (2, 1.0), (3, 1.0), (2, 0.6)]
    return np.array([[k * CASES[c].u_m(i * period_s) for c, k in cases] for i in range(n)])


def _arrivals(n, seed=1, late=3.0):
    rng = np.random.default_rng(seed)
    stamps = [T0 + k * MS for k in range(n)]
    return stamps, [s + int(rng.uniform(0, late) * MS) for s in stamps]


def _drive(steppers, stamps, arrive, rows, step_on, names=None):
    """Feed every stepper the same JointStates as the node does; return each one's outputs."""
    names = names or ['wheel'] + list(JOINTS)[::-1]
    outs = [[] for _ in steppers]
    k = 0
    for tick in range(T0, arrive[-1] + 2 * MS, MS):
        while k < len(stamps) and arrive[k] <= tick:
            positions = [9.9] + list(rows[k])[::-1]
            for st, out in zip(steppers, outs):
                out += st.on_joint_state(names, positions, stamps[k], arrive[k], None, k + 1)[1]
            k += 1
        if step_on == 'timer':
            for st, out in zip(steppers, outs):
                out += st.on_tick(tick)
    return outs


@pytest.mark.parametrize('step_on', ['timer', 'input'])
def test_each_joint_equals_the_offline_replay_of_its_samples_and_parameters(step_on):
    n = 900
    stamps, arrive = _arrivals(n)
    rows = _signals(n)
    st = MultiStepper(PARAMS, NodeSettings(step_on=step_on, input_type='joint_state'), JOINTS)
    (outs,) = _drive([st], stamps, arrive, rows, step_on)
    assert st.counters.accepted == n and st.counters.rejected == 0
    if step_on == 'input':
        assert [o.t_ns for o in outs] == stamps  # one output per sample, at its time
    for j, p in enumerate(PARAMS):
        ref = run_samples(p, [(t - T0) * 1e-9 for t in stamps], rows[:, j])
        idx = np.array([(o.t_ns - T0) // p.dt_ns for o in outs])
        scale = np.max(np.abs(ref['F_d']))
        assert scale > 50.0
        np.testing.assert_allclose([o.F[j] for o in outs], ref['F_d'][idx], rtol=1e-9,
                                   atol=1e-9 * scale)
    # four different dampers
    assert len({round(max(abs(o.F[j]) for o in outs)) for j in range(4)}) == 4


@pytest.mark.parametrize('stamp', ['header', 'receipt'])
@pytest.mark.parametrize('step_on', ['timer', 'input'])
def test_the_bank_equals_one_single_damper_stepper_per_joint(step_on, stamp):
    """The same rules on N lines: late samples, a stale pause, a burst, as N separate nodes."""
    n = 1200
    stamps, arrive = _arrivals(n, seed=4, late=6.0)
    for k in range(500, 560):  # a 0.3 s pause in the publisher, then its backlog at once
        arrive[k] = stamps[560] + 300 * MS
    arrive = list(np.maximum.accumulate(arrive))
    rows = _signals(n)
    settings = {'step_on': step_on, 'input_type': 'joint_state', 'max_force': 900.0,
                'input_stamp': stamp}
    bank = MultiStepper(PARAMS, NodeSettings(**settings), JOINTS)
    singles = [LiveStepper(p, NodeSettings(joint_name=j, **settings))
               for j, p in zip(JOINTS, PARAMS)]
    outs = _drive([bank] + singles, stamps, arrive, rows, step_on)
    for j, single in enumerate(outs[1:]):
        assert [o.t_ns for o in single] == [o.t_ns for o in outs[0]]
        np.testing.assert_allclose([o.F[j] for o in outs[0]], [o.F for o in single],
                                   rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose([o.E_u[j] for o in outs[0]], [o.E_u for o in single],
                                   rtol=1e-12, atol=1e-12)
    c, cs = bank.counters, singles[0].counters
    assert (c.reanchors, c.rewinds, c.clock_jumps, c.dropped_steps) == (
        cs.reanchors, cs.rewinds, cs.clock_jumps, cs.dropped_steps)
    # timer mode on the samples' own times: the stalled writer's backlog is stepped
    assert c.rewinds == (step_on == 'timer' and stamp == 'header')
    assert c.forces_clamped == sum(s.counters.forces_clamped for s in singles) > 0
    clamped = bank.joint_counts[JOINT_COUNTS.index('clamped')].tolist()
    assert clamped == [s.counters.forces_clamped for s in singles]
    j = int(np.argmax(clamped))
    health = bank.joint_health(j, bank.joint_counts[:, j], c)
    assert health.level == ERROR and 'forces clamped at max_force = 900 N' in health.messages[0]


@pytest.mark.parametrize('compiled', [True, False])
def test_the_bank_line_equals_the_scalar_line_column_by_column(compiled):
    rng = np.random.default_rng(7)
    for epoch in (0, T0, 2**62):
        times = epoch + np.cumsum(rng.integers(1, 5 * MS, size=12))
        values = rng.normal(size=(12, 3))
        bank = BankInput(keep=64, compiled=compiled)
        scalars = [PiecewiseLinearInput(keep=64) for _ in range(3)]
        for t, row in zip(times.tolist(), values):
            bank.push(t, row)
            for line, u in zip(scalars, row):
                line.push(t, float(u))
        for start in (int(times[0]) - 3 * MS, int(times[4]) + 12_345, int(times[-1]) - 7):
            half, end = bank.half_end(start, 100_000, 40)
            for j, line in enumerate(scalars):
                h, e = line.half_end(start, 100_000, 40)
                np.testing.assert_array_equal(half[:, j], h)
                np.testing.assert_array_equal(end[:, j], e)
                t = start + 40 * 100_000
                assert bank.value(t)[j] == pytest.approx(line.value(t), rel=1e-15, abs=1e-15)
                assert bank.slope(t)[j] == pytest.approx(line.slope(t), rel=1e-12, abs=1e-12)


def test_energies_and_the_energy_law_per_joint():
    """E of (3.5) per joint is the scalar Damper's; E + D - W - E0 equals P (the law)."""
    n = 600
    stamps, arrive = _arrivals(n, late=0.0)
    rows = _signals(n)
    st = MultiStepper(PARAMS, NodeSettings(input_type='joint_state'), JOINTS)
    _drive([st], stamps, arrive, rows, 'timer')
    bank = st.damper
    res_u, res_l = bank.batch.residuals()
    np.testing.assert_allclose(res_u, bank.batch.P_u, atol=1e-9)
    np.testing.assert_allclose(res_l, bank.batch.P_l, atol=1e-9)
    E_u, E_l = bank.energies()
    for j, p in enumerate(PARAMS):
        d = Damper(p)
        d.U_u, d.V_u, d.U_l, d.V_l = (float(bank.batch.U_u[j]), float(bank.batch.V_u[j]),
                                      float(bank.batch.U_l[j]), float(bank.batch.V_l[j]))
        d._rebase_ledgers()
        assert (E_u[j], E_l[j]) == (d.ledger_u.E, d.ledger_l.E)


def test_a_message_missing_a_joint_or_bad_for_one_is_rejected_and_counted_for_it():
    st = MultiStepper(PARAMS, NodeSettings(input_type='joint_state', max_velocity=2.0,
                                           max_displacement=0.5), JOINTS)
    rows = list(JOINTS)
    ok = [0.0, 0.0, 0.0, 0.0]
    assert st.on_joint_state(rows, ok, T0, T0)[0] is Verdict.ACCEPTED
    assert st.on_joint_state(['fl', 'fr', 'rl'], [0.0] * 3, T0 + MS, T0 + MS)[0] is \
        Verdict.NO_JOINT
    assert st.on_joint_state(rows + ['fr'], [0.0] * 5, T0 + MS, T0 + MS)[0] is \
        Verdict.DUPLICATE_JOINT
    assert st.on_joint_state(rows, [0.0, math.nan, 0.0, 0.0], T0 + MS, T0 + MS)[0] is \
        Verdict.NONFINITE
    assert st.on_joint_state(rows, [0.0, 0.0, 0.0, 0.7], T0 + MS, T0 + MS)[0] is \
        Verdict.DISPLACEMENT
    assert st.on_joint_state(rows, [0.0, 0.0, 0.01, 0.0], T0 + MS, T0 + MS)[0] is \
        Verdict.VELOCITY  # 10 m/s
    assert st.on_joint_state(rows, ok, 0, T0 + MS)[0] is Verdict.NO_STAMP
    assert st.on_joint_state(rows, ok[:3], T0 + MS, T0 + MS)[0] is Verdict.MISMATCH
    counts = dict(zip(JOINT_COUNTS, st.joint_counts.tolist()))
    assert counts == {'missing': [0, 1, 0, 1], 'nonfinite': [0, 1, 0, 0],
                      'displacement': [0, 0, 0, 1], 'velocity': [0, 0, 1, 0],
                      'clamped': [0, 0, 0, 0]}, counts
    c = st.counters
    assert c.rejected_message == 4 and c.rejected == 7 and c.accepted == 1
    # the joint at fault is named by its own status
    health = st.joint_health(3, st.joint_counts[:, 3], c)
    assert health.level >= 1 and any('missing' in m for m in health.messages)
    assert st.on_joint_state(rows, [0.0, 0.0, 0.001, 0.0], T0 + MS, T0 + MS)[0] is \
        Verdict.ACCEPTED


def test_a_joint_reset_is_refused_while_its_rod_moves_and_touches_no_other_joint():
    n = 1500
    stamps, arrive = _arrivals(n, late=0.0)
    rows = _signals(n)
    rows[:, 0] = 0.01  # fl is still
    st = MultiStepper(PARAMS, NodeSettings(input_type='joint_state'), JOINTS)
    _drive([st], stamps, arrive, rows, 'timer')
    before = st.damper.batch._state.copy()
    done, message = st.reset_joint('fr')  # Case 2 at 1.5 s: the rod moves fast
    assert not done and message.startswith("reset of 'fr' refused") and ' N to ' in message
    np.testing.assert_array_equal(st.damper.batch._state, before)
    done, message = st.reset_joint('fl')
    assert done and "reset 'fl'" in message
    after = st.damper.batch._state
    np.testing.assert_array_equal(after[:, 1:], before[:, 1:])  # the other joints untouched
    assert after[0, 0] == 0.01 + PARAMS[0].u_u0  # U_u of fl: its initial value at u_m
    assert st.reset_joint('nose') == (False, "reset refused: no joint 'nose' (joints: fl, fr, "
                                             'rl, rr)')
    ok, text = st.reset(T0 + n * MS)  # every joint: refused, the moving ones would jolt
    assert not ok and 'refused' in text


def test_new_parameters_of_one_joint_keep_every_state_and_apply_to_it_alone():
    n = 800
    stamps, arrive = _arrivals(n, late=0.0)
    rows = _signals(n)
    settings = NodeSettings(input_type='joint_state')
    bank = MultiStepper(PARAMS, settings, JOINTS)
    singles = [LiveStepper(p, NodeSettings(input_type='joint_state', joint_name=j))
               for j, p in zip(JOINTS, PARAMS)]
    half = n // 2
    outs_a = _drive([bank] + singles, stamps[:half], arrive[:half], rows, 'timer')
    new = list(PARAMS)
    new[2] = PARAMS[2].replace(C_d=0.5)
    bank.set_params(new)
    singles[2].set_params(new[2])
    outs_b = _drive([bank] + singles, stamps[half:], arrive[half:], rows[half:], 'timer')
    for j in range(4):
        F_bank = [o.F[j] for o in outs_a[0] + outs_b[0]]
        F_one = [o.F for o in outs_a[j + 1] + outs_b[j + 1]]
        np.testing.assert_allclose(F_bank, F_one, rtol=1e-12, atol=1e-9)
    assert bank.params[2].C_d == 0.5 and bank.params[0].C_d == PARAMS[0].C_d


def test_health_names_a_locked_joint_and_the_node_level_follows():
    st = MultiStepper(PARAMS, NodeSettings(input_type='joint_state'), JOINTS)
    assert st.joint_health(0, st.joint_counts[:, 0], st.counters).state == 'waiting'
    st.on_joint_state(list(JOINTS), [0.0] * 4, T0, T0)
    st.on_tick(T0 + MS)
    assert st.joint_health(1, st.joint_counts[:, 1], st.counters).level == OK
    b = st.damper.batch  # fr: the upper gap closed at its low bound, the lower at its high
    b.U_u[1] = b.u_m[1] + b._lou[1]
    b.U_l[1] = b.u_m[1] + b._hil[1]
    assert st.damper.gaps()[0][1] == 0.0 and st.damper.gaps()[1][1] == 0.0
    assert st.damper.lock_flags().tolist() == [False, True, False, False]
    h = st.joint_health(1, st.joint_counts[:, 1], st.counters)
    assert h.level == ERROR and 'hydraulic lock' in h.messages[0]
    assert st.joint_health(0, st.joint_counts[:, 0], st.counters).level == OK
    assert st.health(T0 + MS, st.counters).level == ERROR


def test_joints_must_be_distinct_and_one_parameter_set_each():
    with pytest.raises(ValueError, match='twice'):
        MultiStepper(PARAMS[:2], NodeSettings(input_type='joint_state'), ('fl', 'fl'))
    with pytest.raises(ValueError, match='one parameter set per joint'):
        MultiStepper(PARAMS[:3], NodeSettings(input_type='joint_state'), JOINTS)


class _Unread(list):
    """Joint names that fail when read: a message whose names must not be looked at."""

    def __getitem__(self, i):
        raise AssertionError('a name was read')

    def __iter__(self):
        raise AssertionError('the names were read')


def test_a_message_of_the_layout_last_found_costs_no_name_comparison():
    """The in-place reader numbers each name block; the same number: the same joint places."""
    st = MultiStepper(PARAMS, NodeSettings(input_type='joint_state'), JOINTS)
    names = ['wheel'] + list(JOINTS)
    assert st.on_joint_state(names, [0.0, 0.1, 0.2, 0.3, 0.4], T0, T0, layout=7)[0] is \
        Verdict.ACCEPTED
    unread = _Unread(names)
    assert st.on_joint_state(unread, [0.0, 0.1, 0.2, 0.3, 0.41], T0 + MS, T0 + MS,
                             layout=7)[0] is Verdict.ACCEPTED
    assert st.latest[1] == (0.1, 0.2, 0.3, 0.41)
    with pytest.raises(AssertionError, match='read'):  # another layout: looked up again
        st.on_joint_state(unread, [0.0] * 5, T0 + 2 * MS, T0 + 2 * MS, layout=8)


def test_a_stale_input_is_a_warning_in_every_joint_status():
    st = MultiStepper(PARAMS, NodeSettings(input_type='joint_state'), JOINTS)
    st.on_joint_state(list(JOINTS), [0.0] * 4, T0, T0)
    st.on_tick(T0 + MS)
    assert st.joint_health(2, st.joint_counts[:, 2], st.counters).state == 'running'
    st.on_tick(T0 + 500 * MS)  # no sample for 0.5 s: beyond the stale bound
    health = st.joint_health(2, st.joint_counts[:, 2], st.counters)
    assert health.state == 'stale' and health.level == 1 and 'stale' in health.messages[-1]
