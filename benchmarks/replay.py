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


"""Bag replay in bounded memory, and a compression bomb refused (section ``replay``)."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

from damper_ros.testing import peak_rss_command, write_inflating_mcap, write_recording

from .report import Table

#: The peer: the replay whole in memory (the samples, then every step's row, then the files).
_WHOLE = ('import sys; import numpy as np; '
          'from damper_ros.core.params import ModelParams; '
          'from damper_ros.core.simulate import run_samples; '
          'from damper_ros.tools.bags import read_bag; '
          'b = read_bag(sys.argv[1], "/rig/displacement"); '
          'run = run_samples(ModelParams(), (b.t_ns - b.t_ns[0]) * 1e-9, b.u); '
          'print(len(run))')
TOPIC = '/rig/displacement'


def _peak(cmd: list[str]) -> tuple[float, float, str]:
    """Run ``cmd``: (wall s, peak RSS MiB, its last stderr line); a failure is a row, too."""
    t = time.perf_counter()
    r = subprocess.run(peak_rss_command(cmd), capture_output=True, text=True)
    wall = time.perf_counter() - t
    last = (r.stderr.strip().splitlines() or [''])[-1]
    rss = float(r.stdout.strip() or 'nan') / 1024
    return wall, rss, (last if r.returncode else '')


def bench_replay(quick: bool) -> Table:
    """Peak memory of ``damper_sim --input BAG`` against the recording's length, and the bomb."""
    table = Table('damper_sim bag replay: memory against the recording, and a compression bomb',
                  ['run', 'recording', 'wall time [s]', 'peak RSS [MiB]', 'rate'])
    sim = [sys.executable, '-m', 'damper_ros.tools.sim']
    lengths = (10, 60) if quick else (60, 300, 1800)
    peaks = {}
    with tempfile.TemporaryDirectory() as tmp:
        for seconds in lengths:
            bag = os.path.join(tmp, f'rec{seconds}')
            size = write_recording(bag, seconds, TOPIC)
            out = [] if seconds > 300 else ['--out', os.path.join(tmp, f'f{seconds}.csv')]
            wall, rss, err = _peak(sim + ['--input', bag, '--topic', TOPIC,
                                          '--out-bag', os.path.join(tmp, f'f{seconds}')] + out)
            peaks[seconds] = rss
            what = '--out-bag' + (' --out CSV' if out else '')
            table.rows.append([f'damper_sim --input BAG {what} (streamed)',
                               f'{seconds} s at 1 kHz, {size / 2**20:.1f} MiB mcap',
                               f'{wall:.1f}', f'{rss:.0f}',
                               err or f'{seconds * 1000 / wall:.3g} samples/s'])
            if seconds == lengths[0]:
                wall, rss, err = _peak([sys.executable, '-c', _WHOLE, bag])
                peer = rss
                table.rows.append(['peer: the same replay whole in memory (read_bag, run_samples)',
                                   f'{seconds} s', f'{wall:.1f}', f'{rss:.0f}',
                                   err or f'{seconds * 1000 / wall:.3g} samples/s'])
        for declared, label in ((2 << 30, 'declares 2 GiB'), (1 << 20, 'declares 1 MiB (a lie)')):
            bomb = os.path.join(tmp, 'bomb.mcap')
            size = write_inflating_mcap(bomb, declared, 2 << 30)
            wall, rss, err = _peak(sim + ['--input', bomb, '--topic', TOPIC])
            table.rows.append([f'a chunk that inflates to 2 GiB, {label}', f'{size / 1e3:.0f} kB',
                               f'{wall:.2f}', f'{rss:.0f}', f'refused: {err[:90]}'])
            table.target(f'the bomb that {label} refused in one line, < 2 s and < 200 MiB',
                         f'{wall:.2f} s, {rss:.0f} MiB', bool(err) and wall < 2 and rss < 200)
    longest = lengths[-1]
    table.target(f'a {longest // 60 or longest} {"min" if longest >= 60 else "s"} '
                 '1 kHz recording replayed in < 200 MB',
                 f'{peaks[longest]:.0f} MiB', peaks[longest] * 2**20 < 200e6)
    growth = peaks[longest] - peaks[lengths[0]]
    table.target('peak memory independent of the length (longest minus shortest < 25 MiB)',
                 f'{growth:+.0f} MiB', growth < 25)
    table.notes += [
        'each run is its own process; peak RSS is its ru_maxrss.  The recording is replayed '
        'with the default parameters (dt = 0.1 ms: 10 model steps per sample), --out-bag at '
        "the node's 1 kHz output rate; the CSV (every step, 20 columns) is written for "
        'recordings up to 5 min (30 min of it would be about 7 GB).',
        f'the peer holds the whole run and writes no file: {peer:.0f} MiB for {lengths[0]} s '
        f'({peer / peaks[lengths[0]]:.2f}x the streamed run with its files); its memory grows '
        "with the recording, the streamed run's does not.",
    ]
    return table
