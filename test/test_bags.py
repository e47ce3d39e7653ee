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

"""Bag replay in damper_sim: bags of both formats built with rosbags, and read back."""

import math
import subprocess
import sys

from damper_ros.core.params import ModelParams
from damper_ros.core.simulate import run_samples
from damper_ros.testing import peak_rss_command, write_inflating_mcap, write_recording
import numpy as np
import pytest
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

pytestmark = pytest.mark.slow  # every test here starts processes

STORE = get_typestore(Stores.ROS2_JAZZY)
SIM = [sys.executable, '-m', 'damper_ros.tools.sim', '--quiet']
T0 = 1_765_000_000_123_456_789  # ns, an epoch time: integer arithmetic only
RATE = 1000.0
N = 1500
PLUGINS = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}


def _samples():
    k = np.arange(N)
    t = T0 + np.round(k * 1e9 / RATE).astype(np.int64) + (k % 7) * 13_000  # jittered instants
    u = 0.02 * np.sin(2 * math.pi * 2.0 * (t - T0) * 1e-9)
    return t, u


def build_bag(path, storage, msgtype='float64', topic='/rig/displacement', joint='damper'):
    """Write a bag folder of 1.5 s of a 2 Hz stroke at jittered 1 kHz; return (t ns, u m)."""
    t, u = _samples()
    with Writer(path, version=9, storage_plugin=PLUGINS[storage]) as w:
        if msgtype == 'float64':
            name = 'std_msgs/msg/Float64'
            conn = w.add_connection(topic, name, typestore=STORE)
            F64 = STORE.types[name]
            for tk, uk in zip(t, u):
                w.write(conn, int(tk) + 250_000, STORE.serialize_cdr(F64(data=float(uk)), name))
        else:
            name = 'sensor_msgs/msg/JointState'
            conn = w.add_connection(topic, name, typestore=STORE)
            JS, Hdr, Time = (STORE.types[n] for n in (
                name, 'std_msgs/msg/Header', 'builtin_interfaces/msg/Time'))
            for tk, uk in zip(t, u):
                sec, nsec = divmod(int(tk), 1_000_000_000)
                msg = JS(header=Hdr(stamp=Time(sec=sec, nanosec=nsec), frame_id=''),
                         name=['other', joint], position=np.array([0.5, uk]),
                         velocity=np.array([], dtype=float), effort=np.array([], dtype=float))
                # logged 3 ms after the stamp: the replay must use header.stamp
                w.write(conn, int(tk) + 3_000_000, STORE.serialize_cdr(msg, name))
    return t, u


def _bag_file(folder):
    files = [p for p in folder.iterdir() if p.suffix in ('.mcap', '.db3')]
    assert len(files) == 1
    return files[0]


def _read_back(path):
    out = {}
    with Reader(path) as r:
        for conn, stamp, raw in r.messages():
            msg = STORE.deserialize_cdr(raw, conn.msgtype)
            out.setdefault(conn.topic, []).append((stamp, msg))
    return out


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
@pytest.mark.parametrize('msgtype', ['float64', 'joint_state'])
def test_bag_replay_equals_the_model_and_is_written_back(tmp_path, storage, msgtype):
    bag = tmp_path / 'run'
    t, u = build_bag(bag, storage, msgtype)
    single = _bag_file(bag)  # the single file works as well as the folder
    out = tmp_path / 'forces'
    args = ['--input', str(single), '--topic', '/rig/displacement', '--out-bag', str(out)]
    if msgtype == 'joint_state':
        args += ['--joint', 'damper']
    r = subprocess.run(SIM + args, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    # the model on the samples at their times: the recorded time for Float64 (logged 0.25 ms
    # after sampling), header.stamp for JointState
    times = t + 250_000 if msgtype == 'float64' else t
    ref = run_samples(ModelParams(), (times - times[0]) * 1e-9, u)
    back = _read_back(out)
    assert set(back) == {'/force', '/energy/upper', '/energy/lower'}
    assert _bag_file(out).suffix == single.suffix  # the input's storage format
    stamps = np.array([s for s, _ in back['/force']])
    F = np.array([m.data for _, m in back['/force']])
    assert stamps[0] == times[0] and np.all(np.diff(stamps) == 1_000_000)  # 1 kHz, bag clock
    rows = np.round((stamps - times[0]) * 1e-9 / 1e-4).astype(int)
    np.testing.assert_allclose(F, ref['F_d'][rows], rtol=1e-12, atol=1e-9)
    E_u = np.array([m.data for _, m in back['/energy/upper']])
    np.testing.assert_allclose(E_u, ref['E_u'][rows], rtol=1e-12, atol=1e-15)
    assert np.max(np.abs(F)) > 100.0


def test_bag_folder_input(tmp_path):
    bag = tmp_path / 'run'
    build_bag(bag, 'mcap')
    r = subprocess.run(SIM + ['--input', str(bag), '--topic', '/rig/displacement'],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


def _one_line_exit_2(args, match):
    r = subprocess.run(SIM + args, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and match in lines[0], r.stderr


def test_bag_without_the_topic(tmp_path):
    bag = tmp_path / 'run'
    build_bag(bag, 'mcap')
    _one_line_exit_2(['--input', str(_bag_file(bag)), '--topic', '/nope'],
                     'no topic /nope; the bag holds /rig/displacement (std_msgs/msg/Float64)')


def test_bag_of_the_wrong_type(tmp_path):
    bag = tmp_path / 'run'
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        name = 'std_msgs/msg/String'
        conn = w.add_connection('/displacement', name, typestore=STORE)
        w.write(conn, T0, STORE.serialize_cdr(STORE.types[name](data='x'), name))
    _one_line_exit_2(['--input', str(_bag_file(bag))],
                     'topic /displacement is std_msgs/msg/String; expected std_msgs/msg/Float64')


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_truncated_bag(tmp_path, storage):
    bag = tmp_path / 'run'
    build_bag(bag, storage)
    f = _bag_file(bag)
    data = f.read_bytes()
    f.write_bytes(data[: len(data) // 2])
    _one_line_exit_2(['--input', str(f), '--topic', '/rig/displacement'], 'cannot read the bag')


def test_joint_state_without_the_joint(tmp_path):
    bag = tmp_path / 'run'
    build_bag(bag, 'mcap', 'joint_state')
    _one_line_exit_2(['--input', str(_bag_file(bag)), '--topic', '/rig/displacement',
                      '--joint', 'knee'], "has no joint 'knee' (names: other, damper)")


def test_an_interrupted_out_bag_leaves_nothing_and_the_next_run_writes_it(tmp_path, monkeypatch):
    """Ctrl-C in the middle of --out-bag: no folder at the path, no hidden leftover."""
    from damper_ros.tools.bags import write_bag  # noqa: PLC0415

    out = tmp_path / 'forces'
    t = np.arange(2000, dtype=np.int64) * 1_000_000
    columns = {'/force': np.ones(2000)}
    written = [0]
    original = Writer.write

    def interrupted(self, conn, stamp, raw):
        written[0] += 1
        if written[0] == 1000:
            raise KeyboardInterrupt
        return original(self, conn, stamp, raw)

    monkeypatch.setattr(Writer, 'write', interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_bag(str(out), 'mcap', t, columns)
    assert list(tmp_path.iterdir()) == []  # neither the bag nor its scratch folder
    monkeypatch.setattr(Writer, 'write', original)
    write_bag(str(out), 'mcap', t, columns)
    assert len(_read_back(out)['/force']) == 2000
    assert [p.name for p in tmp_path.iterdir()] == ['forces']


@pytest.mark.parametrize('kind', ['fifo', 'device', 'folder'])
def test_inputs_that_are_not_regular_files_are_refused_in_one_line(tmp_path, kind):
    """A FIFO would hang the reader and /dev/zero fill the memory: refused before reading."""
    import os  # noqa: PLC0415

    if kind == 'fifo':
        path = tmp_path / 'in.csv'
        os.mkfifo(path)
        want = 'a FIFO, not a regular file'
    elif kind == 'device':
        path, want = '/dev/zero', 'a device, not a regular file'
    else:
        path, want = tmp_path, 'a directory, not a file'
    r = subprocess.run(SIM + ['--input', str(path), '--out', str(tmp_path / 'o.csv')],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and want in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    for args in (['--params', str(path), '--case', '1'],):
        r = subprocess.run(SIM + args, capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and (want in r.stderr or kind == 'folder'), r.stderr


@pytest.mark.parametrize('declared, what', [
    (2 << 30, 'declares 2147483648 bytes decompressed, over the 256 MiB cap'),
    (1 << 20, 'Chunk size mismatch: expected 1048576 bytes'),  # lies: 1 MiB that inflates to 2 GiB
])
def test_a_compression_bomb_is_refused_without_its_memory(tmp_path, declared, what):
    """A 64 kB .mcap whose chunk inflates to 2 GiB: one line, exit 2, and little memory."""
    bomb = tmp_path / 'bomb.mcap'
    assert write_inflating_mcap(str(bomb), declared, 2 << 30) < 100_000
    r = subprocess.run(peak_rss_command(SIM + ['--input', str(bomb), '--topic', '/x']),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and what in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert int(r.stdout) < 200 * 1024, f'peak RSS {int(r.stdout)} kB'  # not the 2 GiB


@pytest.mark.long
def test_replay_memory_does_not_grow_with_the_recording(tmp_path):
    """--out and --out-bag of a 10 s and a 40 s recording: the same peak memory (streamed)."""
    peak = {}
    for seconds in (10, 40):
        bag = tmp_path / f'rec{seconds}'
        write_recording(str(bag), seconds)
        r = subprocess.run(peak_rss_command(SIM + [
            '--input', str(bag), '--topic', '/rig/displacement',
            '--out', str(tmp_path / f'f{seconds}.csv'),
            '--out-bag', str(tmp_path / f'f{seconds}')]),
            capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr
        peak[seconds] = int(r.stdout) / 1024  # MiB
        back = _read_back(tmp_path / f'f{seconds}')
        assert len(back['/force']) == seconds * 1000  # one force per 1 kHz tick, all written
    # whole in memory, 30 s more of recording cost ~300 MiB (10.6 MB per recorded second)
    assert peak[40] < peak[10] + 25, peak
