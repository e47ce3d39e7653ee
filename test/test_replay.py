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

"""A replay in parts is the replay whole: the streamed ``damper_sim`` in bounded memory."""

import math

from damper_ros.core import simulate
from damper_ros.core.params import ModelParams, NodeSettings
from damper_ros.core.simulate import (
    COLUMNS, concat, SampleReplay, summarize, SummaryAccumulator,
)
from damper_ros.tools import sim
import numpy as np
import pytest

T0 = 1_765_000_000_000_000_000  # ns: an epoch time, as a bag holds


def _samples(n=1200, seed=3):
    """Jittered 1 kHz samples of a 2 Hz and 11 Hz stroke that opens and closes both channels."""
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    t = T0 + k * 1_000_000 + rng.integers(-200_000, 200_000, n)
    s = (t - T0) * 1e-9
    u = 0.03 * np.sin(2 * math.pi * 2.0 * s) + 0.004 * np.sin(2 * math.pi * 11.0 * s)
    return t, u


def _whole(settings, live):
    t, u = _samples()
    return simulate.run_samples(ModelParams(), (t - t[0]) * 1e-9, u, settings=settings,
                                live=live)


SETTINGS = {
    'knots': (None, False),
    'live input mode': (NodeSettings(step_on='input'), True),
    'live timer mode': (NodeSettings(step_on='timer'), True),
}


@pytest.mark.parametrize('name', list(SETTINGS))
@pytest.mark.parametrize('feed', [1, 7, 500, 5000])
def test_parts_of_any_size_make_the_same_run(monkeypatch, name, feed):
    """Samples fed 1, 7, 500 or all at a time, rows handed on every 37 rows: the same run."""
    settings, live = SETTINGS[name]
    whole = _whole(settings, live)
    monkeypatch.setattr(simulate, 'PART_ROWS', 37)  # parts end in the middle of a sample's steps
    parts = []
    replay = SampleReplay(ModelParams(), parts.append, settings, live=live)
    t, u = _samples()
    for i in range(0, len(t), feed):
        replay.feed(t[i:i + feed], u[i:i + feed])
    replay.finish()
    assert all(len(p) <= 37 for p in parts)
    joined = concat(parts)
    assert len(joined) == len(whole) > 1000
    for c in COLUMNS:
        np.testing.assert_array_equal(joined[c], whole[c], err_msg=c)
    # the summary of the parts is the summary of the whole
    acc = SummaryAccumulator()
    for p in parts:
        acc.add(p)
    assert acc.result(replay.stepper.damper) == summarize(whole)
    assert sum(summarize(whole).proj_counts.values()) > 0  # the projections are exercised


def test_the_plot_keeps_a_bounded_evenly_strided_subset(monkeypatch):
    """--plot of a run of any length: at most MAX_PLOT_ROWS rows, every stride-th step."""
    monkeypatch.setattr(sim, 'MAX_PLOT_ROWS', 1000)
    whole = _whole(None, False)
    parts = []
    replay = SampleReplay(ModelParams(), parts.append)
    t, u = _samples()
    replay.feed(t, u)
    replay.finish()
    rows = sim._PlotRows()
    for p in parts:
        rows.add(p)
    kept = rows.mapping()
    assert rows.stride > 1 and len(kept['t']) <= 1000
    np.testing.assert_array_equal(kept['t'], whole['t'][::rows.stride])
    np.testing.assert_array_equal(kept['F_d'], whole['F_d'][::rows.stride])
