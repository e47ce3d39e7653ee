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
A serialized sensor_msgs/JointState read in place: the stamp, ``name`` and ``position``.

rclpy's deserialisation builds a Python string for every joint name: 1.3 ms for a message
of 10,000 joints, more than a 1 kHz stream leaves per message.  :class:`JointStateReader`
reads the CDR bytes instead (the OMG DDS-XTypes classic CDR that rmw_fastrtps writes: a
4-byte encapsulation header, then each primitive aligned to its size, counted from the
end of that header, and strings as a uint32 length with the terminating NUL): the stamp, the
``name`` block, and the ``position`` array.  The ``name`` block of the last layout is kept
with the offsets of its strings; a message whose block is byte for byte the same (one
``memcmp``) reuses them, so a message costs O(1) Python work whatever its joints.  The
result is a :class:`JointStateView` whose ``name`` and ``position`` are read-only
sequences, handed to :meth:`damper_ros.core.stream.LiveStepper.on_joint_state`, which
applies the same rules as to a deserialised message.  Big-endian or malformed bytes raise
``ValueError``; the node then falls back to rclpy's deserialisation.  No rclpy here.
"""

from __future__ import annotations

from dataclasses import dataclass
import struct
from typing import Optional, Sequence

from .cdr import CDR_LE, F64 as _F64

__all__ = ['JointStateReader', 'JointStateView']

_U32 = struct.Struct('<I')
_I32 = struct.Struct('<i')


def _align(offset: int, size: int) -> int:
    """Return ``offset`` (from the buffer's start) aligned to ``size`` after the header."""
    body = offset - 4
    return 4 + ((body + size - 1) & ~(size - 1))


class _Names(Sequence):
    """The joint names of a message, decoded on access from the block's string offsets."""

    def __init__(self, raw: bytes, base: int, offsets: list[int]) -> None:
        self._raw, self._base, self._offsets = raw, base, offsets

    def __len__(self) -> int:
        return len(self._offsets)

    def __getitem__(self, i):  # noqa: D105
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        start = self._base + self._offsets[i]
        (n,) = _U32.unpack_from(self._raw, start)
        return self._raw[start + 4:start + 3 + n].decode('utf-8', 'replace')


class _Doubles(Sequence):
    """A float64 array of a message, unpacked on access."""

    def __init__(self, raw: bytes, start: int, count: int) -> None:
        self._raw, self._start, self._count = raw, start, count

    def __len__(self) -> int:
        return self._count

    def __getitem__(self, i):  # noqa: D105
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(self._count))]
        if not -self._count <= i < self._count:
            raise IndexError(i)
        return _F64.unpack_from(self._raw, self._start + 8 * (i % self._count))[0]


@dataclass
class JointStateView:
    """What the node needs of a JointState: ``header.stamp`` (sec, nanosec), name, position."""

    sec: int
    nanosec: int
    name: Sequence[str]
    position: Sequence[float]
    #: the reader's layout number: equal numbers, byte for byte the same ``name`` block
    #: (0: not known, e.g. a deserialised message)
    layout: int = 0


class JointStateReader:
    """Read serialized JointState messages, keeping the ``name`` layout of the last one."""

    def __init__(self) -> None:
        self._block: Optional[bytes] = None  # the last name block, count included
        self._offsets: list[int] = []  # its strings' offsets, from the block's start
        self.layouts = 0  # name blocks scanned in full (a new layout each)

    def read(self, raw: bytes) -> JointStateView:
        """Return the stamp, names and positions of ``raw``; ``ValueError`` if it is not one."""
        if len(raw) < 24 or raw[:2] != CDR_LE:
            raise ValueError('not a little-endian CDR JointState')
        try:
            sec = _I32.unpack_from(raw, 4)[0]
            nanosec = _U32.unpack_from(raw, 8)[0]
            (frame_len,) = _U32.unpack_from(raw, 12)
            names_at = _align(16 + frame_len, 4)
            (count,) = _U32.unpack_from(raw, names_at)
            end = self._block_end(raw, names_at, count)
            pos_at = _align(end, 4)
            (n_pos,) = _U32.unpack_from(raw, pos_at)
            first = _align(pos_at + 4, 8)
            if first + 8 * n_pos > len(raw):
                raise ValueError('position array beyond the message')
        except struct.error:
            raise ValueError('truncated JointState') from None
        return JointStateView(sec, nanosec, _Names(raw, names_at, self._offsets),
                              _Doubles(raw, first, n_pos), self.layouts)

    def _block_end(self, raw: bytes, names_at: int, count: int) -> int:
        """Return where the name block ends; scan it (a new layout) unless it is the last one."""
        block = self._block
        if block is not None and raw[names_at:names_at + len(block)] == block:
            return names_at + len(block)
        if count > len(raw) // 5:  # each name is at least a length and a NUL
            raise ValueError('name count beyond the message')
        offsets, at = [], names_at + 4
        for _ in range(count):
            at = _align(at, 4)
            (n,) = _U32.unpack_from(raw, at)
            if n < 1 or at + 4 + n > len(raw):
                raise ValueError('a name beyond the message')
            offsets.append(at - names_at)
            at += 4 + n
        self._block, self._offsets = bytes(raw[names_at:at]), offsets
        self.layouts += 1
        return at
