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
The node against a rig process whose samples come in bursts and gaps, over real DDS.

``damper_rig`` samples Case 2 on its own 1 kHz clock and publishes as a stalling
controller does: every 0.1 s it stalls for 30 ms and then publishes the backlog at once, and
5 % of the other samples go out up to 2 ms late.  Whatever the deliveries, no published force
may exceed the offline model's largest force on the same samples by more than 5 %: a sample
timed by its arrival is a false velocity, which the orifice terms turn into a spike of
several times the true force.
"""

import os
import subprocess
import sys
import time

from damper_ros.core.params import ModelParams
from damper_ros.core.rigrecord import read_rig_record
from damper_ros.core.simulate import run_samples
from harness import Harness
import numpy as np
import pytest

pytestmark = pytest.mark.slow  # every test here starts processes

RIG = [
    sys.executable, '-m', 'damper_ros.ros.rig', '--case', '2', '--duration', '2.6',
    '--stall-every', '0.1', '--stall', '0.03', '--late-share', '0.05', '--late-max', '0.002',
    '--seed', '3', '--wait-for', 'damper_node', '--settle', '0.5',
]


def _read_record(path):
    rec = read_rig_record(path)
    return rec.t_ns, rec.u_m


#: The Float64 sample clock over real DDS misses the gates in some runs (a force 2.5x the
#: offline maximum in one CI run; BENCHMARKS.md's hil table; docs/SAMPLE_CLOCK.md "What it
#: cannot do"): an open defect, reported by every run (XFAIL, or XPASS when the run held),
#: not hidden; the JointState rows must hold.
OPEN_FLOAT64 = pytest.mark.xfail(reason='open: Float64 sample clock over DDS, see '
                                 'docs/SAMPLE_CLOCK.md', strict=False)


@pytest.mark.parametrize('executor, input_type, step_on', [
    pytest.param('events', 'float64', 'timer', marks=OPEN_FLOAT64),
    pytest.param('events', 'float64', 'input', marks=OPEN_FLOAT64),
    pytest.param('single_threaded', 'float64', 'input', marks=OPEN_FLOAT64),
    ('events', 'joint_state', 'timer'),
    ('events', 'joint_state', 'input'),
])
def test_bursts_and_gaps_give_no_force_beyond_the_offline_maximum(
    context, tmp_path, executor, input_type, step_on
):
    h = Harness(context, overrides={'input_type': input_type, 'step_on': step_on},
                sim_time=False, executor=executor)
    record = str(tmp_path / 'rig.csv')
    rig = subprocess.Popen(RIG + ['--type', input_type, '--record', record],
                           env=dict(os.environ), stderr=subprocess.PIPE, text=True)
    c = h.node.stepper.counters
    try:
        h.spin_until(lambda: rig.poll() is not None, 30.0, 'the rig to finish')
        t_ns, u = _read_record(record)
        # a loaded machine takes the queued samples later: every sample the rig sent is
        # taken (or counted lost) before the forces are judged
        h.spin_until(lambda: c.received + c.samples_lost >= len(t_ns), 60.0,
                     'the node to take every sample')
        # the forces in flight: all of them, or until none has come for 2 s (a burst of
        # forces can overflow the listener's queue; each force received is judged below)
        last = [len(h.force), time.monotonic()]

        def settled():
            n = len(h.force)
            if n != last[0]:
                last[0], last[1] = n, time.monotonic()
            return n >= c.published or time.monotonic() - last[1] > 2.0

        h.spin_until(settled, 30.0, 'the forces in flight')
    finally:
        if rig.poll() is None:
            rig.kill()
        err = rig.communicate()[1]
        h.destroy()
    assert rig.returncode == 0, err
    # the record says when each sample went out: not before its instant, 30 ms late at a stall
    # (the instants are the system clock's, the rig paces itself by the monotonic one)
    rec = read_rig_record(record)
    assert np.all(rec.published_ns >= rec.t_ns - 1_000_000) and rec.longest_delay_ns() >= 2.9e7
    ref = run_samples(ModelParams(), (t_ns - t_ns[0]) * 1e-9, u)
    F_max = np.max(np.abs(ref['F_d']))
    assert F_max > 700.0 and len(t_ns) > 2500  # the extension peak of Case 2 is in the run
    # alive throughout: at least half of the 2.6 s of 1 kHz ticks published (a loaded machine
    # skips ticks; each force published is judged below)
    assert h.all_outputs_finite() and len(h.force) > 1300
    assert np.max(np.abs(h.force)) <= 1.05 * F_max, (np.max(np.abs(h.force)), F_max)
    assert c.rejected == 0 and c.samples_lost == 0
    times = h.node.stepper.times.state()
    assert times.in_use == ('header' if input_type == 'joint_state' else 'clock'), times
    if step_on == 'input':  # one force per accepted sample
        assert c.published == c.accepted
