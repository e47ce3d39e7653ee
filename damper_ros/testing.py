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
Test helpers: DDS isolation for launch-free tests, and a hostile bag for a reader's tests.

A ROS domain id no other process on this machine holds: for the package's own tests and
benchmarks, and for a rig's pytest that starts ``damper_node`` in-process or as a process:
claim an id, export it as ``ROS_DOMAIN_ID`` (or pass it to ``rclpy.init(domain_id=...)``),
release it after.  A domain id is claimed with an ``flock`` on
``/tmp/damper_ros_domain_<id>.lock`` and held until released, so two test or benchmark runs
never share a domain.  Pair it with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` so nothing
leaves loopback.  No ROS import here.

:func:`write_inflating_mcap` writes a small ``.mcap`` whose one chunk inflates to any size
(a compression bomb), to show that a bag reader refuses it without taking the memory;
:func:`write_recording` a rig's Float64 recording of any length; :func:`peak_rss_command`
measures a command's own peak memory.
"""

from __future__ import annotations

import fcntl
import math
import os
import random
import sys
import time
from typing import IO

__all__ = ['claim_domain', 'release_domain', 'DOMAIN_IDS', 'peak_rss_command',
           'write_inflating_mcap', 'write_recording']

#: Valid Fast DDS domain ids, without 0 (the default that an unconfigured process uses).
DOMAIN_IDS = range(1, 233)


def claim_domain() -> tuple[int, IO]:
    """Claim a free domain id; returns ``(id, lock)``: keep ``lock`` open while using the id."""
    ids = list(DOMAIN_IDS)
    random.Random(os.getpid() ^ time.monotonic_ns()).shuffle(ids)
    for domain in ids:
        fh = open(
            f'/tmp/damper_ros_domain_{domain}.lock', 'w'
        )  # noqa: SIM115 - held by the caller
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            continue
        return domain, fh
    raise RuntimeError('no free ROS domain id on this machine')


def release_domain(lock: IO) -> None:
    """Release a domain id claimed by :func:`claim_domain` (``lock`` is its lock file)."""
    fcntl.flock(lock, fcntl.LOCK_UN)
    lock.close()


def _record(op: int, body: bytes) -> bytes:
    return bytes([op]) + len(body).to_bytes(8, 'little') + body


def _string(text: str) -> bytes:
    raw = text.encode()
    return len(raw).to_bytes(4, 'little') + raw


def write_inflating_mcap(path: str, declared: int, inflated: int) -> int:
    """
    Write an unindexed ``.mcap`` of one zstd chunk of ``inflated`` zero bytes; return its size.

    The chunk record states ``declared`` as its uncompressed size (the MCAP specification's
    Chunk record: start and end time, uncompressed size and CRC, compression, records), so
    ``declared < inflated`` is a chunk that lies about its size.  Zeros compress about
    30,000:1: 2 GiB is a file of about 70 kB, built in about a second without holding it.
    """
    from backports import zstd  # noqa: PLC0415 - a dependency of rosbags on Python < 3.14

    comp = zstd.ZstdCompressor()
    block = bytes(1 << 20)
    parts = [comp.compress(block) for _ in range(inflated >> 20)]
    parts.append(comp.compress(bytes(inflated & ((1 << 20) - 1))))
    parts.append(comp.flush())
    data = b''.join(parts)
    chunk = (b'\0' * 16 + declared.to_bytes(8, 'little') + b'\0' * 4 + _string('zstd')
             + len(data).to_bytes(8, 'little') + data)
    magic = b'\x89MCAP0\r\n'
    blob = b''.join([magic, _record(0x01, _string('ros2') + _string('damper_ros.testing')),
                     _record(0x06, chunk), _record(0x0F, b'\0' * 4),
                     _record(0x02, b'\0' * 20), magic])
    with open(path, 'wb') as f:
        f.write(blob)
    return len(blob)


#: Runs argv[1:], passes its stderr on (the last 2,000 characters), prints its peak RSS.
_PEAK_RSS = ('import resource, subprocess, sys; '
             'r = subprocess.run(sys.argv[1:], capture_output=True, text=True); '
             'sys.stderr.write(r.stderr[-2000:]); '
             'print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss); '
             'sys.exit(r.returncode)')


def peak_rss_command(argv: list[str]) -> list[str]:
    """
    Return a command that runs ``argv`` and prints its peak RSS in kB (``ru_maxrss``).

    The figure is the command's own: it is the only child of a fresh interpreter, whatever
    else the caller has run.  The exit status and stderr are the command's.
    """
    return [sys.executable, '-c', _PEAK_RSS, *argv]


def write_recording(path: str, seconds: float, topic: str = '/rig/displacement') -> int:
    """
    Write a rosbag2 folder (mcap) of ``seconds`` of std_msgs/Float64 at 1 kHz; return its bytes.

    A 2 Hz, 20 mm stroke as a rig records it, from an epoch time, one message per ms.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: PLC0415 - only for bags
    from rosbags.typesys import get_typestore, Stores  # noqa: PLC0415

    store = get_typestore(Stores.ROS2_JAZZY)
    name = 'std_msgs/msg/Float64'
    F64 = store.types[name]
    t0 = 1_765_000_000_000_000_000
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection(topic, name, typestore=store)
        for k in range(int(seconds * 1000)):
            u = 0.02 * math.sin(2 * math.pi * 2.0 * k * 1e-3)
            w.write(conn, t0 + k * 1_000_000, store.serialize_cdr(F64(data=u), name))
    return sum(os.path.getsize(os.path.join(path, f)) for f in os.listdir(path))
