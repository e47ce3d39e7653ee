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
N dampers behind one JointState stream, through the single damper's stream policy.

:class:`MultiStepper` is :class:`~damper_ros.core.stream.LiveStepper` over N input lines:
one sample time per message (its ``header.stamp``), N displacements, N dampers on the
compiled batch stepper (:class:`~damper_ros.core.bank.DamperBank`).  Every rule of the
stream (the writer, the sample times, stale input, the step cap, the tick grid, the
re-anchors) is the single damper's, applied to the message as a whole, so the N forces of
an output share one model time.  What is per joint:

* a message is rejected when a joint is missing from it (or appears twice), or when a
  joint's value is not finite, beyond ``max_displacement`` or implies a speed beyond
  ``max_velocity``; the message counts once in the stream's counters and once for each
  joint that caused it (:attr:`MultiStepper.joint_counts`, rows :data:`JOINT_COUNTS`), as
  does each force clamped at ``max_force``;
* the model: parameters, state, energies, projections and lock of each damper;
* :meth:`MultiStepper.reset_joint`: one damper's sub-pistons to their initial state,
  refused (as ``~/reset`` is) if that would step its force by more than
  ``RESET_FORCE_STEP_N``.

Outputs are :class:`~damper_ros.core.stream.Output` whose ``F``, ``E_u`` and ``E_l`` are
arrays in ``joints`` order.  No rclpy.
"""

from __future__ import annotations

import math
from typing import Optional, Sequence

import numpy as np

from .bank import BankInput, DamperBank
from .batch import BatchDamper
from .params import ModelParams, NodeSettings
from .stream import (
    ERROR, Health, LiveStepper, OK, RESET_FORCE_STEP_N, StreamCounters, TRACK_KEEP,
    Verdict, WARN,
)

__all__ = ['JOINT_COUNTS', 'JOINT_REJECTIONS', 'MultiStepper']

#: The per-joint counts, rows of :attr:`MultiStepper.joint_counts`: the messages rejected
#: for that joint, by reason, and its forces clamped at ``max_force``.
JOINT_COUNTS = ('missing', 'nonfinite', 'displacement', 'velocity', 'clamped')
_MISSING, _NONFINITE, _DISPLACEMENT, _VELOCITY, _CLAMPED = range(len(JOINT_COUNTS))
#: The rows of :data:`JOINT_COUNTS` that count rejected messages.
JOINT_REJECTIONS = JOINT_COUNTS[:_CLAMPED]


class MultiStepper(LiveStepper):
    """
    The dampers of ``joints`` (parameters ``params``, in that order) behind one stream.

    ``settings.input_type`` is ``joint_state``; see the module docstring for the rules.
    """

    def __init__(self, params: Sequence[ModelParams], settings: NodeSettings,
                 joints: Sequence[str], **kwargs) -> None:
        if len(params) != len(joints) or not joints:
            raise ValueError('one parameter set per joint, at least one joint')
        if len(set(joints)) != len(joints):
            raise ValueError(f'joint names appear twice: {list(joints)}')
        self.joints = tuple(joints)
        self._bank_params = list(params)
        self.joint_counts = np.zeros((len(JOINT_COUNTS), len(joints)), dtype=np.int64)
        self._layout: Optional[tuple[int, list]] = None  # (entries, the joints' indices)
        super().__init__(params[0], settings, **kwargs)
        self.params = list(params)

    @property
    def N(self) -> int:
        """Return the number of dampers."""
        return len(self.joints)

    # -- the bank in place of the single damper --------------------------------------
    def _make_damper(self, params: ModelParams, backend: Optional[str]) -> DamperBank:
        batch_backend = {'python': 'numpy'}.get(backend, backend) if backend else None
        return DamperBank(self._bank_params, backend=batch_backend)

    def _new_track(self) -> BankInput:
        return BankInput(keep=TRACK_KEEP, compiled=self.damper.backend == 'c')

    def _check_value(self, u: tuple) -> Optional[Verdict]:
        max_u = self._rules.max_u
        if all(map(math.isfinite, u)) and max(map(abs, u)) <= max_u:  # the usual case
            return None
        c = self.counters
        bad = np.array([not math.isfinite(x) for x in u])
        if bad.any():
            c.rejected_nonfinite += 1
            self.joint_counts[_NONFINITE] += bad
            return Verdict.NONFINITE
        c.rejected_displacement += 1
        self.joint_counts[_DISPLACEMENT] += np.abs(u) > max_u
        return Verdict.DISPLACEMENT

    @staticmethod
    def _value_at(positions, place: list) -> tuple:
        return tuple([float(positions[i]) for i in place])

    @staticmethod
    def _repeated(u: tuple, u_ref: tuple) -> bool:
        return u == u_ref

    def _too_fast(self, u: tuple, u_ref: tuple, span_s: float) -> bool:
        limit = self._rules.max_v * span_s
        fast = [abs(a - b) > limit for a, b in zip(u, u_ref)]
        if any(fast):
            self.joint_counts[_VELOCITY] += fast
            return True
        return False

    def _first_velocity(self, u0: tuple, u1: tuple, span_s: float) -> tuple:
        v = tuple([(b - a) / span_s for a, b in zip(u0, u1)])
        max_v = self._rules.max_v
        return (0.0,) * len(v) if max_v and max(map(abs, v)) > max_v else v

    def _shift_of(self, u: tuple, held: tuple) -> tuple:
        return tuple([a - b for a, b in zip(u, held)])

    @staticmethod
    def _between(u0: tuple, u1: tuple, w: float) -> tuple:
        return tuple([a + (b - a) * w for a, b in zip(u0, u1)])

    def _advance(self, n: int) -> tuple:
        track, t0, dt_ns = self._track, self.model_ns, self._dt_ns
        u_half, u_end = track.half_end(t0, dt_ns, n)
        v = track.slope(t0 + n * dt_ns)
        self.damper.advance(u_half, u_end, v)
        return v

    def _evaluate(self) -> tuple[list, list, list]:
        F = self.damper.force(self.v_m).tolist()
        E_u, E_l = self.damper.energies()
        return F, E_u.tolist(), E_l.tolist()

    @staticmethod
    def _finite(F: list, E_u: list, E_l: list) -> bool:
        return all(map(math.isfinite, F)) and all(map(math.isfinite, E_u)) and all(
            map(math.isfinite, E_l))

    def _clamp(self, F: list, limit: float) -> tuple[list, int]:
        over = [abs(f) > limit for f in F]
        if not any(over):
            return F, 0
        self.joint_counts[_CLAMPED] += over
        return [math.copysign(min(abs(f), limit), f) for f in F], sum(over)

    def _fmt(self, u) -> str:
        if isinstance(u, float):
            return f'{u:.6g}'
        return '[' + ', '.join(f'{j} {x:.6g}' for j, x in zip(self.joints, u)) + ']'

    def _velocities(self) -> np.ndarray:
        """v_m of every damper, m/s (0 at an anchor)."""
        return np.broadcast_to(np.asarray(self.v_m, dtype=float), (self.N,)).copy()

    def _reset_forces(self, u: tuple) -> tuple[float, float]:
        v = self._velocities()
        trial = BatchDamper(self.params, np.array(u), backend='numpy')
        now_F = np.array(self.damper.force(v))
        reset_F = trial.force(v)
        j = int(np.argmax(np.abs(reset_F - now_F)))
        return float(now_F[j]), float(reset_F[j])

    # -- input -------------------------------------------------------------------------
    # on_joint_state is LiveStepper's: a message's checks and its layout, with every joint's
    # place (a message without one of the joints, or with one twice, is rejected and counted
    # in that joint's ``missing`` count) and the joints' positions as its value
    def _find_place(self, names) -> tuple[Optional[list], Optional[Verdict]]:
        """
        Return the joints' places in ``names`` (or the verdict that rejects the message).

        Found once per layout (the entries' count and the names at the places found): a
        message of the same layout costs N name comparisons.
        """
        layout, n = self._layout, len(names)
        if layout is not None and layout[0] == n and all(
                names[i] == joint for i, joint in zip(layout[1], self.joints)):
            return layout[1], None
        where: dict = {}
        for k, name in enumerate(names):
            where.setdefault(name, []).append(k)
        missing = np.array([len(where.get(j, ())) != 1 for j in self.joints])
        if missing.any():
            self.joint_counts[_MISSING] += missing
            doubled = any(len(where.get(j, ())) > 1 for j in self.joints)
            return None, Verdict.DUPLICATE_JOINT if doubled else Verdict.NO_JOINT
        index = [where[j][0] for j in self.joints]
        self._layout = (n, index)
        return index, None

    # -- reset -----------------------------------------------------------------------
    def _initial_text(self) -> str:
        return "each joint's u_u0, v_u0, u_l0, v_l0"

    def reset_joint(self, joint: str) -> tuple[bool, str]:
        """
        Reset one damper's sub-pistons to their initial values relative to its u_m.

        Refused, state untouched, when it would step that damper's force by more than
        ``RESET_FORCE_STEP_N`` (the rod moves, or the sub-pistons have not relaxed).  The
        model time and the other dampers are not touched.  Return (done, the message).
        """
        if joint not in self.joints:
            return False, f"reset refused: no joint '{joint}' (joints: {', '.join(self.joints)})"
        self._apply_pending()
        if self.latest is None:
            return True, 'nothing to reset: no displacement received yet'
        j = self.joints.index(joint)
        u = float(self.damper.u_m[j])
        v = self._velocities()
        now_F = float(np.array(self.damper.force(v))[j])
        trial = BatchDamper([self.params[j]], np.array([u]), backend='numpy')
        reset_F = float(trial.force(v[j:j + 1])[0])
        if abs(reset_F - now_F) > RESET_FORCE_STEP_N:
            return False, (
                f"reset of '{joint}' refused: it would step its force from {now_F:.4g} N to "
                f'{reset_F:.4g} N (v_m = {v[j]:.4g} m/s); a rig follows that as a jolt. Reset '
                f'when the rod is still and the force within {RESET_FORCE_STEP_N:g} N of the '
                "reset state's")
        self.damper.reset_one(j, u)
        self._checkpoint = None  # a state from before the reset
        p = self.params[j]
        message = (f"reset '{joint}': sub-pistons to their initial values (u_u0 = {p.u_u0!r} m, "
                   f'v_u0 = {p.v_u0!r} m/s, u_l0 = {p.u_l0!r} m, v_l0 = {p.v_l0!r} m/s) relative '
                   f'to u_m = {u!r} m; its energy ledgers, projection and lock counts cleared')
        self._log(OK, message)
        return True, message

    # -- health --------------------------------------------------------------------------
    def joint_health(self, j: int, counts: np.ndarray, period: StreamCounters) -> Health:
        """
        Return damper ``j``'s level, state and reasons.

        ``counts`` holds its counts of the last period (rows :data:`JOINT_COUNTS`),
        ``period`` the stream's counts of that period.
        """
        if self.latest is None:
            return Health(WARN, 'waiting', ['waiting for the first sample'])
        level, msgs = OK, []
        for row, count in zip(JOINT_REJECTIONS, counts):
            if count:
                level = max(level, WARN)
                msgs.append(f'{count} messages rejected: {row}')
        if counts[_CLAMPED]:
            level = ERROR
            msgs.append(f'{counts[_CLAMPED]} forces clamped at max_force = '
                        f'{self.settings.max_force:g} N')
        if self.anchored and bool(self.damper.lock_flags()[j]):
            level = ERROR
            msgs.append('hydraulic lock: both channels closed, C_m held at C_m_max')
        if self.stale:  # the message's input, every joint's
            level = max(level, WARN)
            msgs.append('input stale: u_m held')
        return Health(level, 'stale' if self.stale else 'running', msgs)
