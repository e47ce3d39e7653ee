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
rosbag2 recordings in and out of ``damper_sim``, without a ROS install (``rosbags``, pure Python).

A bag is a rosbag2 folder (``metadata.yaml`` and its files) or a single ``.mcap`` or
``.db3`` file.  Read: std_msgs/Float64 timed by its recorded (log) time, or
sensor_msgs/JointState timed by ``header.stamp`` with the position of one joint.  Written:
``force``, ``energy/upper`` and ``energy/lower`` (std_msgs/Float64) at the bag's own
times, as a rosbag2 folder in the storage format of the input, which ``ros2 bag play``,
Foxglove and PlotJuggler open.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
import math
import os
from pathlib import Path
import shutil
import tempfile
from typing import Iterator, Optional, Sequence

import numpy as np

from .common import InputError
from ..core.files import input_problem

__all__ = ['BAG_SUFFIXES', 'BagInput', 'BagStream', 'BagWriter', 'CHUNK_MESSAGES',
           'MAX_CHUNK_BYTES', 'is_bag', 'mcap_problem', 'read_bag', 'write_bag']

#: File suffixes of single-file bags, and the storage each one is.
BAG_SUFFIXES = {'.mcap': 'mcap', '.db3': 'sqlite3'}
FLOAT64 = 'std_msgs/msg/Float64'
JOINT_STATE = 'sensor_msgs/msg/JointState'


def is_bag(path: str) -> bool:
    """Return True for a ``.mcap`` or ``.db3`` file or a rosbag2 folder."""
    p = Path(path)
    return p.suffix.lower() in BAG_SUFFIXES or (p.is_dir() and (p / 'metadata.yaml').exists())


def _typestore():
    from rosbags.typesys import get_typestore, Stores  # noqa: PLC0415

    return get_typestore(Stores.ROS2_JAZZY)


@dataclass
class BagInput:
    """Samples of a bag: times in ns (the bag's clock), values in m, and where they came from."""

    t_ns: np.ndarray
    u: np.ndarray
    topic: str
    msgtype: str
    storage: str  # 'mcap' or 'sqlite3'


#: Messages read from a bag per part: 8,192 samples are 128 kB of arrays (the rows they
#: produce are handed on in bounded parts by the replay), so reading does not grow either.
CHUNK_MESSAGES = 8_192
#: The most a single mcap chunk may decompress to (bytes): rosbag2 writes chunks of about
#: 1 MiB, and a chunk is held whole while its messages are read, so a larger declared or
#: actual size is refused before (or while) it is decompressed: a compression bomb is not.
MAX_CHUNK_BYTES = 256 * 1024 * 1024
_MCAP_MAGIC = b'\x89MCAP0\r\n'
_OP_FOOTER, _OP_CHUNK = 0x02, 0x06


def mcap_problem(path: Path, cap: int = MAX_CHUNK_BYTES) -> str:
    """
    Return why the mcap file at ``path`` is refused (a chunk declaring more than ``cap``), or ''.

    Reads the record headers only (op code, length and a chunk's declared sizes, as in the
    MCAP specification's record layout), seeking over every body, so it costs a few bytes
    per chunk.  Damage is left to the reader, which reports it.
    """
    with open(path, 'rb') as f:
        if f.read(8) != _MCAP_MAGIC:
            return ''
        end = os.fstat(f.fileno()).st_size
        while f.tell() + 9 <= end:
            head = f.read(9)
            op, length = head[0], int.from_bytes(head[1:], 'little')
            body = f.tell()
            if op == _OP_FOOTER:
                break
            if op == _OP_CHUNK and length >= 24:
                declared = int.from_bytes(f.read(24)[16:], 'little')  # uncompressed_size
                if declared > cap:
                    return (f'an mcap chunk at byte {body - 9} declares {declared} bytes '
                            f'decompressed, over the {cap // 2**20} MiB cap per chunk '
                            '(a compression bomb or not a rosbag2 recording)')
            f.seek(body + length)
    return ''


def _bounded_decompressors(cap: int = MAX_CHUNK_BYTES) -> None:
    """
    Make rosbags' mcap reader decompress a chunk to at most its declared size (and ``cap``).

    rosbags decompresses a chunk whole and compares its size afterwards, so a chunk that
    declares a small size and inflates to gigabytes is only caught after the memory is
    taken.  Here the decompressors stop one byte past the declared size, which rosbags
    then refuses as a size mismatch (reported as a damaged bag).  ``DECOMPRESSORS`` is a
    module table of ``rosbags.rosbag2.storage_mcap``; nothing else of rosbags is changed.
    """
    from rosbags.rosbag2 import storage_mcap  # noqa: PLC0415 - only for bags

    table = storage_mcap.DECOMPRESSORS
    if getattr(table, 'damper_ros_bounded', False):
        return

    def zstd(data: bytes, size: int) -> bytes:
        return storage_mcap.zstd.ZstdDecompressor().decompress(data, min(size, cap) + 1)

    def lz4(data: bytes, size: int) -> bytes:
        from lz4.frame import LZ4FrameDecompressor  # noqa: PLC0415

        return LZ4FrameDecompressor().decompress(data, min(size, cap) + 1)

    bounded = _Table(table)
    bounded.update({'zstd': zstd, 'lz4': lz4})
    storage_mcap.DECOMPRESSORS = bounded


class _Table(dict):
    damper_ros_bounded = True


def _storage_of(reader, path: Path) -> str:
    if path.suffix.lower() in BAG_SUFFIXES:
        return BAG_SUFFIXES[path.suffix.lower()]
    ident = getattr(getattr(reader, 'metadata', None), 'storage_identifier', None)
    if ident is None:  # a folder: the storage of its files
        files = [f.suffix for f in path.iterdir()]
        return 'mcap' if '.mcap' in files else 'sqlite3'
    return str(ident)


class BagStream:
    """
    The displacement samples of one topic of a bag, read in parts of bounded size.

    A context manager: ``with BagStream(path, topic, joint) as bag: for t_ns, u in bag: ...``
    yields arrays of at most :data:`CHUNK_MESSAGES` samples (times in ns on the bag's clock,
    values in m).  Float64 is timed by its recorded (log) time, JointState by
    ``header.stamp`` with the position of ``joint``.  Every problem is an
    :class:`InputError` of one line: a missing, unreadable or truncated bag, a bag without
    the topic, a topic of another type, a JointState without the joint, non-finite or
    non-increasing samples, fewer than two samples, an mcap chunk over the cap.
    """

    def __init__(self, path: str, topic: str, joint: str = '',
                 chunk: int = CHUNK_MESSAGES) -> None:
        self.path, self.topic, self.joint, self.chunk = path, topic, joint, chunk
        self.msgtype = ''
        self.storage = ''
        self.count = 0  # messages on the topic, from the bag's index
        self.t0_ns: Optional[int] = None
        self.last_ns: Optional[int] = None
        self.read = 0
        self._reader = None
        self._conns: list = []

    def __enter__(self) -> 'BagStream':
        from rosbags.rosbag2 import Reader  # noqa: PLC0415 - only for bags

        p = Path(self.path)
        problem = input_problem(self.path, folder_ok=True, max_bytes=None)
        if problem:
            raise InputError(
                f'{self.path}: {"no such bag" if problem == "no such file" else problem}')
        for f in [p] if p.is_file() else sorted(p.glob('*.mcap')):
            problem = mcap_problem(f)
            if problem:
                raise InputError(f'{self.path}: {problem}')
        _bounded_decompressors()
        with self._one_line():
            self._reader = Reader(p)
            self._reader.open()
            self._select(p)
        return self

    def _select(self, p: Path) -> None:
        conns = [c for c in self._reader.connections if c.topic == self.topic]
        if not conns:
            found = ', '.join(sorted({f'{c.topic} ({c.msgtype})'
                                      for c in self._reader.connections}))
            raise InputError(f'{self.path}: no topic {self.topic}; the bag holds '
                             f'{found or "none"}')
        self.msgtype = conns[0].msgtype
        if self.msgtype not in (FLOAT64, JOINT_STATE):
            raise InputError(f'{self.path}: topic {self.topic} is {self.msgtype}; '
                             f'expected {FLOAT64} or {JOINT_STATE}')
        self.storage = _storage_of(self._reader, p)
        self.count = sum(int(getattr(c, 'msgcount', 0) or 0) for c in conns)
        self._conns = conns

    def __exit__(self, *exc) -> None:
        if self._reader is not None:
            self._reader.close()
            self._reader = None

    @contextmanager
    def _one_line(self):
        try:
            yield
        except InputError:
            raise
        except Exception as exc:  # noqa: BLE001 - rosbags raises many kinds for a damaged file
            what = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise InputError(
                f'{self.path}: cannot read the bag (truncated or damaged?): {what}') from None

    def __iter__(self) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        store = _typestore()
        t_ns: list[int] = []
        us: list[float] = []
        with self._one_line():
            for conn, stamp, raw in self._reader.messages(connections=self._conns):
                msg = store.deserialize_cdr(raw, conn.msgtype)
                if self.msgtype == FLOAT64:
                    t, u = int(stamp), float(msg.data)
                else:
                    t, u = _joint(self.path, msg, self.joint, self.read)
                self._check(t, u)
                t_ns.append(t)
                us.append(u)
                if len(t_ns) == self.chunk:
                    yield np.array(t_ns, dtype=np.int64), np.array(us)
                    t_ns, us = [], []
        if self.read < 2:
            raise InputError(f'{self.path}: topic {self.topic} holds {self.read} messages; '
                             'need at least 2')
        if t_ns:
            yield np.array(t_ns, dtype=np.int64), np.array(us)

    def _check(self, t: int, u: float) -> None:
        k = self.read
        if not math.isfinite(u):
            raise InputError(f'{self.path}: message {k} on {self.topic}: u_m = {u!r}, '
                             'expected a finite number')
        if self.last_ns is not None and t <= self.last_ns:
            raise InputError(f'{self.path}: message {k} on {self.topic}: time {t} ns does '
                             f'not increase (previous {self.last_ns} ns)')
        if self.t0_ns is None:
            self.t0_ns = t
        self.last_ns = t
        self.read += 1


def _joint(path: str, msg, joint: str, k: int) -> tuple[int, float]:
    names = list(msg.name)
    if joint:
        if joint not in names:
            raise InputError(f'{path}: JointState message {k} has no joint {joint!r} '
                             f'(names: {", ".join(names) or "none"})')
        i = names.index(joint)
    elif len(names) == 1:
        i = 0
    else:
        raise InputError(f'{path}: JointState message {k} holds {len(names)} joints; '
                         'name one with --joint')
    if i >= len(msg.position):
        raise InputError(f'{path}: JointState message {k}: no position for {names[i]!r}')
    t = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
    if t == 0:
        raise InputError(f'{path}: JointState message {k}: header.stamp is zero')
    return t, float(msg.position[i])


class BagWriter:
    """
    Float64 topics written at given times into a new rosbag2 folder, part by part.

    A context manager: ``with BagWriter(path, storage, topics) as w: w.write(t_ns, columns)``
    (``columns``: topic name to values, one per time).  ``storage`` is ``'mcap'`` or
    ``'sqlite3'``.  The folder must not exist.  The bag is written into a hidden folder
    beside it and renamed to ``path`` once whole, so an error or a Ctrl-C leaves nothing at
    ``path`` (and the hidden folder is removed).
    """

    def __init__(self, path: str, storage: str, topics: Sequence[str]) -> None:
        if os.path.lexists(path):
            raise InputError(f'{path}: exists; a bag is written to a new folder')
        self.path, self.storage, self.topics = path, storage, list(topics)
        self._scratch = ''
        self._writer = None
        self._conns: dict = {}

    def __enter__(self) -> 'BagWriter':
        from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: PLC0415

        self._store = _typestore()
        self._Float64 = self._store.types[FLOAT64]
        plugin = StoragePlugin.MCAP if self.storage == 'mcap' else StoragePlugin.SQLITE3
        parent, name = os.path.split(os.path.abspath(self.path))
        os.makedirs(parent, exist_ok=True)
        # the bag under its own name (its files are named after it) in a hidden folder of this run
        self._scratch = tempfile.mkdtemp(prefix=f'.{name}.partial-', dir=parent)
        self._tmp = os.path.join(self._scratch, name)
        try:
            self._writer = Writer(self._tmp, version=9, storage_plugin=plugin)
            self._writer.open()
            self._conns = {t: self._writer.add_connection(t, FLOAT64, typestore=self._store)
                           for t in self.topics}
        except BaseException:
            shutil.rmtree(self._scratch, ignore_errors=True)
            raise
        return self

    def write(self, t_ns: Sequence[int], columns: dict[str, Sequence[float]]) -> None:
        """Append one message per topic at each time of ``t_ns`` (int ns)."""
        values = {name: np.asarray(columns[name], dtype=float) for name in self.topics}
        serialize, F64 = self._store.serialize_cdr, self._Float64
        for i, t in enumerate(t_ns):
            for name, conn in self._conns.items():
                self._writer.write(conn, int(t), serialize(F64(data=float(values[name][i])),
                                                           FLOAT64))

    def __exit__(self, kind, exc, tb) -> None:
        try:
            self._writer.close()
            if kind is None:
                os.rename(self._tmp, self.path)
        finally:  # an error or a Ctrl-C (KeyboardInterrupt) too: nothing half-written stays
            shutil.rmtree(self._scratch, ignore_errors=True)


def read_bag(path: str, topic: str, joint: str = '') -> BagInput:
    """Read all the displacement samples of ``topic`` (:class:`BagStream` states the rules)."""
    with BagStream(path, topic, joint) as bag:
        parts = list(bag)
        return BagInput(np.concatenate([t for t, _ in parts]),
                        np.concatenate([u for _, u in parts]), topic, bag.msgtype, bag.storage)


def write_bag(path: str, storage: str, t_ns: Sequence[int],
              columns: dict[str, Sequence[float]]) -> None:
    """Write Float64 topics ``columns`` at times ``t_ns`` as a new bag (:class:`BagWriter`)."""
    with BagWriter(path, storage, list(columns)) as writer:
        writer.write(t_ns, columns)
