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
The node's output topics: one damper's, or N dampers' (``joint_names``).

One damper: ``force`` (F_d of (2.9), N), ``energy/upper`` and ``energy/lower`` (E of (3.5),
J, with every ``energy_every``-th force), and when set the WrenchStamped on ``wrench_topic``
and the effort command on ``effort_topic`` (both -F_d, the force on the rod).  N dampers:
the same three per joint under ``<joint>/``, ``<joint>/wrench`` when ``wrench_topic`` is set,
and one effort command of N entries in ``joint_names`` order; each tick publishes every
joint's force first, then the energies, then the wrenches and the effort.  What each carries is
:func:`damper_ros.core.outputs.frame`'s rule.

The Float64 topics (three per damper and tick) are published as their serialized bytes
(:func:`damper_ros.core.cdr.float64_bytes`): rclpy's conversion of a message object is
most of the cost of a publish.  The other messages are made once and refilled.
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

from geometry_msgs.msg import WrenchStamped
from rclpy.publisher import Publisher
from std_msgs.msg import Float64, Float64MultiArray

from ..core.cdr import float64_bytes
from ..core.outputs import energies_due, frame, stamp_of
from ..core.params import NodeSettings
from ..core.stream import Output

__all__ = ['DamperOutputs', 'JointOutputs']

#: ``make(msg_type, topic)``: the node's publisher factory (a lifecycle publisher in the
#: managed node).
MakeFn = Callable[[Any, str], Any]


def _bytes_publish(pub: Any) -> Callable[[bytes], None]:
    """
    Return the call that publishes serialized bytes on ``pub``.

    A plain Publisher: the rcl publisher's own ``publish_raw`` (``Publisher.publish`` checks
    the argument's type and takes the handle on each call, a third of a publish's time; the
    node destroys its publishers only with itself, on the thread that publishes).  Any other
    (a lifecycle publisher, which publishes only while active): its ``publish``.
    """
    return pub.handle.publish_raw if type(pub) is Publisher else pub.publish


class _Wrench:
    """A WrenchStamped publisher whose message carries -F_d on ``wrench_axis``."""

    def __init__(self, make: MakeFn, topic: str, settings: NodeSettings) -> None:
        self.pub = make(WrenchStamped, topic)
        self.msg = WrenchStamped()
        self.msg.header.frame_id = settings.wrench_frame
        self.axis = settings.wrench_axis

    def publish(self, rod: float, sec: int, nanosec: int) -> None:
        msg = self.msg
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        setattr(msg.wrench.force, self.axis, rod)
        self.pub.publish(msg)


class DamperOutputs:
    """The topics of one damper (``prefix``: a joint's ``<joint>/``)."""

    def __init__(self, make: MakeFn, settings: NodeSettings, prefix: str = '',
                 wrench_topic: str = '', effort: bool = True) -> None:
        self.force = make(Float64, prefix + 'force')
        self.e_u = make(Float64, prefix + 'energy/upper')
        self.e_l = make(Float64, prefix + 'energy/lower')
        self._raw = tuple(_bytes_publish(p) for p in (self.force, self.e_u, self.e_l))
        topic = wrench_topic or settings.wrench_topic
        self.wrench = _Wrench(make, topic, settings) if topic else None
        self.effort = (make(Float64MultiArray, settings.effort_topic)
                       if effort and settings.effort_topic else None)
        self._effort = Float64MultiArray(data=[0.0])
        self.energy_every = settings.energy_every

    @property
    def publishers(self) -> list:
        """Return every publisher made."""
        pubs = [self.force, self.e_u, self.e_l]
        pubs += [self.wrench.pub] if self.wrench is not None else []
        return pubs + ([self.effort] if self.effort is not None else [])

    def publish(self, out: Output, published: int) -> None:
        """Publish output ``out``, the ``published``-th (from 1)."""
        f = frame(out, published, self.energy_every)
        self._send(f.F, f.E_u, f.E_l, f.energies, f.rod, f.sec, f.nanosec)
        if self.effort is not None:
            self._effort.data[0] = f.rod
            self.effort.publish(self._effort)

    def _send(self, F: float, E_u: float, E_l: float, energies: bool, rod: float, sec: int,
              nanosec: int) -> None:
        force, e_u, e_l = self._raw
        force(float64_bytes(F))
        if energies:
            e_u(float64_bytes(E_u))
            e_l(float64_bytes(E_l))
        if self.wrench is not None:
            self.wrench.publish(rod, sec, nanosec)


class JointOutputs:
    """The topics of N dampers: each joint's under ``<joint>/``, one effort command of N."""

    def __init__(self, make: MakeFn, settings: NodeSettings, joints: Sequence[str]) -> None:
        self.joints = [
            DamperOutputs(make, settings, f'{j}/', f'{j}/wrench' if settings.wrench_topic else '',
                          effort=False)
            for j in joints
        ]
        self.effort = (make(Float64MultiArray, settings.effort_topic)
                       if settings.effort_topic else None)
        self._effort = Float64MultiArray(data=[0.0] * len(joints))
        self.energy_every = settings.energy_every
        # every joint's force first, then the energies: the rig's inputs go out first
        self._forces = tuple(j._raw[0] for j in self.joints)
        self._upper = tuple(j._raw[1] for j in self.joints)
        self._lower = tuple(j._raw[2] for j in self.joints)
        self._wrenches = tuple(j.wrench for j in self.joints if j.wrench is not None)

    @property
    def publishers(self) -> list:
        """Return every publisher made."""
        pubs = [p for j in self.joints for p in j.publishers]
        return pubs + ([self.effort] if self.effort is not None else [])

    def publish(self, out: Output, published: int) -> None:
        """Publish output ``out`` (arrays in joint order), the ``published``-th (from 1)."""
        for pub, F in zip(self._forces, out.F):
            pub(float64_bytes(F))
        if energies_due(published, self.energy_every):
            for pub, E in zip(self._upper, out.E_u):
                pub(float64_bytes(E))
            for pub, E in zip(self._lower, out.E_l):
                pub(float64_bytes(E))
        if not (self._wrenches or self.effort is not None):
            return
        rods = [-F for F in out.F]
        if self._wrenches:
            sec, nanosec = stamp_of(out.t_ns)
            for wrench, rod in zip(self._wrenches, rods):
                wrench.publish(rod, sec, nanosec)
        if self.effort is not None:
            self._effort.data = rods
            self.effort.publish(self._effort)
