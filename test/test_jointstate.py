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

"""The in-place CDR readers and writer (JointState, Float64) against rclpy's serialisation."""

import struct
import time

from damper_ros.core.cdr import float64_bytes, float64_value
from damper_ros.core.jointstate import JointStateReader
from damper_ros.ros.reader import float64_of
from hypothesis import given, strategies as st
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

names = st.lists(st.text(min_size=0, max_size=9), min_size=0, max_size=12)
floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


@given(frame=st.text(max_size=9), names=names, data=st.data(),
       sec=st.integers(-2**31, 2**31 - 1), nanosec=st.integers(0, 2**32 - 1))
def test_the_reader_reads_what_rclpy_deserialises(frame, names, data, sec, nanosec):
    """Every shape: frame_id and names of any length, positions of any length and value."""
    n_pos = data.draw(st.integers(0, 14))
    pos = data.draw(st.lists(floats, min_size=n_pos, max_size=n_pos))
    vel = data.draw(st.lists(floats, max_size=3))
    msg = JointState(name=names, position=pos, velocity=vel, effort=[])
    msg.header.frame_id, msg.header.stamp.sec, msg.header.stamp.nanosec = frame, sec, nanosec
    raw = serialize_message(msg)
    ref = deserialize_message(raw, JointState)
    reader = JointStateReader()
    for _ in range(2):  # a new layout, then the kept one
        view = reader.read(raw)
        assert (view.sec, view.nanosec) == (ref.header.stamp.sec, ref.header.stamp.nanosec)
        assert list(view.name) == list(ref.name)
        np.testing.assert_array_equal(np.array(list(view.position)), np.array(ref.position))
    assert reader.layouts == 1


@given(value=floats)
def test_float64_bytes_are_rclpys_and_read_back(value):
    """The node's Float64 outputs are rclpy's bytes; its input reader reads rclpy's bytes."""
    raw = serialize_message(Float64(data=value))
    assert float64_bytes(value) == raw
    for read in (float64_value(raw), float64_of(raw), float64_of(Float64(data=value))):
        assert read == value or (np.isnan(read) and np.isnan(value))
    assert np.float64(deserialize_message(float64_bytes(value), Float64).data).tobytes() == (
        np.float64(value).tobytes())


def test_float64_bytes_of_either_byte_order_are_read_and_others_are_nan():
    """A big-endian writer's bytes are read in its order; bytes of no Float64 are NaN."""
    big_endian = b'\x00\x00\x00\x00' + struct.pack('>d', -2.5)
    assert float64_value(big_endian) == float64_of(big_endian) == -2.5
    for junk in (b'', b'\x00\x01\x00', b'\x00\x01\x00\x00\x01'):
        with pytest.raises(ValueError):
            float64_value(junk)
        assert np.isnan(float64_of(junk))


def test_a_changed_layout_is_scanned_again_and_truncated_bytes_are_refused():
    reader = JointStateReader()
    a = serialize_message(JointState(name=['fl', 'fr'], position=[1.0, 2.0]))
    b = serialize_message(JointState(name=['fr', 'fl'], position=[3.0, 4.0]))
    assert list(reader.read(a).name) == ['fl', 'fr']
    view = reader.read(b)
    assert list(view.name) == ['fr', 'fl'] and list(view.position) == [3.0, 4.0]
    assert reader.layouts == 2
    for cut in (3, 20, 30, 50):  # the header, the names, the positions cut short
        with pytest.raises(ValueError):
            JointStateReader().read(b[:cut])


def test_a_10k_joint_message_is_read_without_touching_every_name():
    """The second message of a layout: a few microseconds, against rclpy's milliseconds."""
    msg = JointState(name=[f'j{k}' for k in range(10_000)], position=[0.0] * 10_000)
    msg.position[7777] = 0.25
    raw = serialize_message(msg)
    reader = JointStateReader()
    reader.read(raw)
    t = time.perf_counter()
    for _ in range(200):
        view = reader.read(raw)
        u = view.position[7777]
        name = view.name[7777]
    ours = (time.perf_counter() - t) / 200
    t = time.perf_counter()
    for _ in range(20):
        deserialize_message(raw, JointState)
    theirs = (time.perf_counter() - t) / 20
    assert u == 0.25 and name == 'j7777' and len(view.name) == 10_000
    print(f'10k joints: {ours * 1e6:.1f} us in place, {theirs * 1e6:.0f} us by rclpy')
    assert reader.layouts == 1
