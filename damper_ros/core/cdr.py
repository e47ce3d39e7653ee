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
Classic CDR as a ROS 2 middleware writes a message: the few facts the in-place readers share.

A serialized message (what ``rclpy.serialization`` gives, what a raw subscription takes and
what a publisher sends as bytes) is the RTPS serialized payload: a 4-byte encapsulation
header (a representation identifier, RTPS 2.3 section 10.5 Table 10.3, then two option
bytes, zero), then the fields in order, each primitive aligned to its size counted from
the end of that header.  A std_msgs/Float64 is that header and its double: 12 bytes.
No rclpy here.
"""

from __future__ import annotations

import struct

__all__ = ['CDR_BE', 'CDR_LE', 'ENCAPSULATION_LE', 'F64', 'float64_bytes', 'float64_value']

#: The representation identifiers of classic CDR, little-endian (CDR_LE) and big-endian.
CDR_LE = b'\x00\x01'
CDR_BE = b'\x00\x00'
#: The encapsulation header of a little-endian stream: CDR_LE and zero options.
ENCAPSULATION_LE = CDR_LE + b'\x00\x00'
#: A float64 in little-endian order.
F64 = struct.Struct('<d')
#: A serialized std_msgs/Float64: the header, then ``data`` at the stream's offset 0, in
#: the byte order its identifier names.
_FLOAT64 = {CDR_LE: struct.Struct('<4xd'), CDR_BE: struct.Struct('>4xd')}
FLOAT64_SIZE = 12


#: A serialized little-endian std_msgs/Float64 in one pack: the header, then ``data``.
_FLOAT64_LE = struct.Struct('<4sd')


def float64_bytes(value: float) -> bytes:
    """Return std_msgs/Float64 ``data = value`` serialized, byte for byte as rclpy does."""
    return _FLOAT64_LE.pack(ENCAPSULATION_LE, value)


def float64_value(raw: bytes) -> float:
    """Return ``data`` of a serialized std_msgs/Float64; ``ValueError`` if it is not one."""
    layout = _FLOAT64.get(raw[:2])
    if len(raw) != FLOAT64_SIZE or layout is None:
        raise ValueError('not a classic CDR Float64')
    return layout.unpack(raw)[0]
