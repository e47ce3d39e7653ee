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

"""damper_sweep: Dask against one process, restarts, the characteristic against the dyno."""

import os
import subprocess
import sys

from damper_ros.core.dyno import Programme, run_dyno
from damper_ros.core.params import ModelParams
from damper_ros.core.sweep import characteristic_columns, lhs_designs, run_chunk
import numpy as np
import pyarrow.parquet as pq
import pytest

pytestmark = pytest.mark.slow  # every test here starts processes

SWEEP = [sys.executable, '-m', 'damper_ros.tools.sweep', '--no-progress', '--vary',
         'C_d=0.5:0.9', '--vary', 'K_u=15000:35000', '--lhs', '24', '--chunk', '6',
         '--velocities', '0.1,0.3,1.0', '--settle-cycles', '2', '--set', 'rho=835.0']


def _csv(path):
    return np.loadtxt(path, delimiter=',', skiprows=1)


def test_chunk_rows_equal_single_dyno_runs():
    """A design's row is damper_dyno's figures for that design alone."""
    base = ModelParams(rho=835.0)
    prog = Programme.fixed_stroke(0.05, [0.1, 0.3, 1.0], settle_cycles=2)
    rows = lhs_designs(base, {'C_d': (0.5, 0.9), 'K_u': (15000.0, 35000.0)}, 3, seed=4)
    table = run_chunk(base, ['C_d', 'K_u'], rows, prog)
    cols = characteristic_columns(prog)
    for row, out in zip(rows, table):
        r = run_dyno(base.replace(C_d=row[0], K_u=row[1]), prog)
        for j, c in enumerate(r.curves):
            assert out[3 * j] == c.F_ext and out[3 * j + 1] == c.F_comp
            assert out[3 * j + 2] == pytest.approx(c.work, rel=1e-12)
        assert out[cols.index('knee_ext')] == r.knee('ext')


@pytest.mark.long
def test_dask_run_equals_the_single_process_run(tmp_path):
    one = tmp_path / 'one.csv'
    two = tmp_path / 'two.parquet'
    r1 = subprocess.run(SWEEP + ['--workers', '0', '--out', str(one)],
                        capture_output=True, text=True, timeout=300)
    assert r1.returncode == 0, r1.stderr
    r2 = subprocess.run(SWEEP + ['--workers', '2', '--out', str(two)],
                        capture_output=True, text=True, timeout=300)
    assert r2.returncode == 0, r2.stderr
    assert '2 local workers' in r2.stdout
    t = pq.read_table(two)
    b = np.column_stack([t[c].to_numpy() for c in t.column_names])
    a = _csv(one)
    assert a.shape == (24, 3 + 3 * 3 + 2)
    np.testing.assert_array_equal(a, b)  # bit for bit
    assert np.all(np.isfinite(a))


@pytest.mark.long
def test_a_restart_computes_only_the_missing_chunks(tmp_path):
    out = tmp_path / 's.csv'
    r = subprocess.run(SWEEP + ['--workers', '0', '--out', str(out)], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0 and '4 of 4 chunks computed' in r.stdout, r.stdout + r.stderr
    first = _csv(out)
    os.unlink(tmp_path / 's.csv.parts' / 'chunk_00002.npy')  # as if stopped before it
    r = subprocess.run(SWEEP + ['--workers', '0', '--out', str(out)], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0 and '1 of 4 chunks computed' in r.stdout, r.stdout + r.stderr
    np.testing.assert_array_equal(_csv(out), first)
    # a planted part under the valid KEY (numbers of the right shape, no checksum of this
    # sweep) is computed again, not merged; so is a part whose checksum no longer matches
    planted = tmp_path / 's.csv.parts' / 'chunk_00001.npy'
    np.save(planted, np.zeros((6, first.shape[1] - 3)))
    os.unlink(str(planted) + '.sha256')
    with open(tmp_path / 's.csv.parts' / 'chunk_00003.npy', 'r+b') as fh:
        fh.seek(-8, os.SEEK_END)
        fh.write(np.float64(1e9).tobytes())
    r = subprocess.run(SWEEP + ['--workers', '0', '--out', str(out)], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0 and '2 of 4 chunks computed' in r.stdout, r.stdout + r.stderr
    np.testing.assert_array_equal(_csv(out), first)
    # the same folder for another sweep is refused, not mixed in
    r = subprocess.run(SWEEP[:-2] + ['--set', 'rho=800.0', '--workers', '0', '--out', str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and 'holds the chunks of another sweep' in r.stderr


@pytest.mark.parametrize('args, match', [
    (['--vary', 'C_d=0.9'], 'expected NAME=LOW:HIGH'),
    (['--vary', 'C_d=0.5:1.5'], "parameter 'C_d' = 1.5 is out of range"),
    (['--vary', 'n_s_u=1:4'], 'not a double parameter'),
])
def test_bad_sweeps_exit_2(tmp_path, args, match):
    r = subprocess.run([sys.executable, '-m', 'damper_ros.tools.sweep', '--grid', '3',
                        '--out', str(tmp_path / 'x.csv')] + args,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and match in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


@pytest.mark.long
def test_an_existing_scheduler(tmp_path):
    """``--scheduler ADDRESS``: the chunks run on a cluster the sweep did not start."""
    from dask.distributed import LocalCluster  # noqa: PLC0415

    one = tmp_path / 'one.csv'
    r = subprocess.run(SWEEP + ['--workers', '0', '--out', str(one)], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        out = tmp_path / 'remote.csv'
        r = subprocess.run(SWEEP + ['--scheduler', cluster.scheduler_address, '--out', str(out)],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        assert cluster.scheduler_address in r.stdout
    np.testing.assert_array_equal(_csv(out), _csv(one))


def test_a_closed_scheduler_fails_within_the_timeout_in_one_line(tmp_path):
    """Nothing listens on port 1: one line within --connect-timeout, no parts folder left."""
    out = tmp_path / 's.csv'
    r = subprocess.run(SWEEP + ['--scheduler', 'tcp://127.0.0.1:1', '--connect-timeout', '2',
                                '--out', str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert 'no Dask scheduler answered within 2 s' in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and 'Traceback' not in r.stderr
    assert not (tmp_path / 's.csv.parts').exists() and not out.exists()


def test_the_local_cluster_admits_only_its_own_client():
    """The default LocalCluster speaks TLS with its own certificates: no other process joins."""
    from dask.distributed import Client  # noqa: PLC0415
    from damper_ros.tools.sweep import local_cluster  # noqa: PLC0415
    from distributed.security import Security  # noqa: PLC0415

    cluster, security = local_cluster(1)
    try:
        assert cluster.scheduler_address.startswith('tls://')
        with Client(cluster, security=security) as own:
            assert own.submit(sum, [1, 2], pure=False).result() == 3
        plain = cluster.scheduler_address.replace('tls://', 'tcp://')
        for address, sec in ((plain, None), (cluster.scheduler_address, Security.temporary())):
            with pytest.raises(Exception):  # noqa: B017 - refused however the comm says it
                Client(address, security=sec, timeout=3)
    finally:
        cluster.close()
