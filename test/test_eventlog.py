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


"""The rate limit of the event logs (damper_ros.core.eventlog), on a clock of the test's own."""

from damper_ros.core.eventlog import EventLog


def test_each_kind_passes_a_burst_per_window_then_counts_and_reports_the_rest():
    now = [0.0]
    lines = []
    log = EventLog(lambda level, msg: lines.append((level, msg)), lambda: now[0], burst=3,
                   window_s=10.0)
    for k in range(100):
        log(0, f'reset: sub-pistons to their initial values relative to u_m = {k * 0.01} m')
        log(1, f'input stale for {k} s')
    assert len(lines) == 6 and log.suppressed == 194  # 3 of each kind
    now[0] = 10.5
    log(0, 'reset: sub-pistons to their initial values relative to u_m = 7.0 m')
    assert lines[-1][1].endswith('(97 more like it in the last 10 s not logged)')
    log(0, 'parameters changed: rho = 835.0')  # another kind: its own budget
    assert lines[-1] == (0, 'parameters changed: rho = 835.0')
    assert log.suppressed == 194
