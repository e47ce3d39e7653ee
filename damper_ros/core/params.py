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
The one definition of every damper_ros parameter.

Each parameter is declared exactly once, here, with its type, unit, default,
allowed range and description.  The parameter-file reader (:mod:`.paramfile`),
the validator (:func:`validate`), the node's ``declare_parameter`` calls and the
parameter table in the docs (``python -m damper_ros.core.params --markdown``) are all
generated from :data:`SPECS`.

Defaults are Table 1 of Watanabe & Yoshikawa (2024) as printed (see
``docs/MODEL.md`` for the readings of the paper that this project follows).

No rclpy import here: the model core, the offline simulator and the tests use
this module without ROS.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
import math
import os
import re
from typing import Any, Mapping, NamedTuple, Optional, Sequence

__all__ = [
    'Spec',
    'ModelParams',
    'NodeSettings',
    'SPECS',
    'MODEL_SPECS',
    'NODE_SPECS',
    'NODE_NAME',
    'JOINT_SPECS',
    'joint_key',
    'joint_params',
    'check_joint_value',
    'PendingParameters',
    'validate',
    'validate_value',
    'default_parameter_file',
    'markdown_table',
]

#: The node name the parameter file is keyed by (also accepted: ``/**``).
NODE_NAME = 'damper_node'

_INF = math.inf


@dataclass(frozen=True)
class Spec:
    """
    One parameter: name, type, unit, default, allowed range, description.

    ``lo``/``hi`` bound the value; ``lo_open``/``hi_open`` make a bound strict.
    ``choices`` lists the allowed strings of a string parameter (none: any string that
    ``pattern`` matches in full).
    """

    name: str
    kind: type
    default: Any
    unit: str
    description: str
    group: str
    lo: float = -_INF
    hi: float = _INF
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[str, ...] = ()
    read_only: bool = False
    pattern: str = ''
    pattern_text: str = ''

    # -- text -------------------------------------------------------------
    def range_text(self) -> str:
        """Return the allowed range as text, e.g. ``(0, inf) kg`` or ``one of timer, input``."""
        if self.kind is bool:
            return 'true or false'
        if self.kind in (str, tuple):
            return 'one of ' + ', '.join(self.choices) if self.choices else self.pattern_text
        lo = '-inf' if self.lo == -_INF else _num(self.lo)
        hi = 'inf' if self.hi == _INF else _num(self.hi)
        left = '(' if (self.lo_open or self.lo == -_INF) else '['
        right = ')' if (self.hi_open or self.hi == _INF) else ']'
        text = f'{left}{lo}, {hi}{right}'
        if self.kind is int:
            text = 'integer in ' + text
        return f'{text} {self.unit}'.rstrip() if self.unit != '1' else text

    @property
    def closed_range(self) -> bool:
        """Return True if the range is a finite closed interval (expressible as a ROS range)."""
        return (
            self.kind not in (str, bool, tuple)
            and math.isfinite(self.lo)
            and math.isfinite(self.hi)
            and not self.lo_open
            and not self.hi_open
        )

    # -- checks -----------------------------------------------------------
    def _check_names(self, value: Any) -> tuple:
        """Return a string array as a tuple: entries that match, none twice, at most MAX_JOINTS."""
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            raise ValueError(f"parameter '{self.name}' = {value!r} is not allowed; expected a "
                             f'string array of {self.pattern_text}')
        bad = [v for v in value if re.fullmatch(self.pattern, v) is None]
        twice = sorted({v for v in value if list(value).count(v) > 1})
        if bad or twice or len(value) > MAX_JOINTS:
            what = (f'{bad[0]!r} is not a name' if bad else f'{twice[0]!r} appears twice' if twice
                    else f'{len(value)} names')
            raise ValueError(f"parameter '{self.name}' = {list(value)!r} is not allowed "
                             f'({what}); allowed: {self.pattern_text}')
        return tuple(value)

    def check(self, value: Any) -> Any:
        """
        Return ``value`` if it has the right type and lies in range; else raise ValueError.

        The message names the parameter, the value and the allowed range.
        """
        if self.kind is float:
            # bool is an int subclass; an int is refused for a double, as ROS 2 does.
            if isinstance(value, bool) or not isinstance(value, float):
                hint = f' (write {float(value)!r})' if _is_int(value) else ''
                raise ValueError(
                    f"parameter '{self.name}' = {value!r} has type {_type_name(value)}; "
                    f'expected a double{hint}; allowed range {self.range_text()}'
                )
            if not math.isfinite(value):
                raise ValueError(
                    f"parameter '{self.name}' = {value!r} is not finite; "
                    f'allowed range {self.range_text()}'
                )
        elif self.kind is int:
            if not _is_int(value):
                raise ValueError(
                    f"parameter '{self.name}' = {value!r} has type {_type_name(value)}; "
                    f'expected an integer; allowed range {self.range_text()}'
                )
        elif self.kind is bool:
            if not isinstance(value, bool):
                raise ValueError(
                    f"parameter '{self.name}' = {value!r} has type {_type_name(value)}; "
                    'expected a boolean (true or false)'
                )
            return value
        elif self.kind is tuple:
            return self._check_names(value)
        elif self.kind is str:
            if self.choices:
                bad = not isinstance(value, str) or value not in self.choices
            else:
                bad = not isinstance(value, str) or re.fullmatch(self.pattern, value) is None
            if bad:
                raise ValueError(
                    f"parameter '{self.name}' = {value!r} is not allowed; "
                    f'allowed: {self.range_text()}'
                )
            return value
        lo_bad = value <= self.lo if self.lo_open else value < self.lo
        hi_bad = value >= self.hi if self.hi_open else value > self.hi
        if lo_bad or hi_bad:
            raise ValueError(
                f"parameter '{self.name}' = {value!r} is out of range; "
                f'allowed range {self.range_text()}'
            )
        return value


def _num(x: float) -> str:
    return repr(int(x)) if float(x).is_integer() and abs(x) < 1e15 else repr(x)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _type_name(value: Any) -> str:
    return {bool: 'bool', int: 'integer', float: 'double', str: 'string'}.get(
        type(value), type(value).__name__
    )


def _p(default: Any, unit: str, description: str, group: str, **kw: Any) -> Any:
    """Return a dataclass field with the parameter's :class:`Spec` as metadata."""
    return field(
        default=default,
        metadata={
            'spec': dict(default=default, unit=unit, description=description, group=group, **kw)
        },
    )


_POS = {'lo': 0.0, 'lo_open': True}  # (0, inf)
_NONNEG = {'lo': 0.0}  # [0, inf)
_COUNT = {'lo': 1, 'hi': 10_000}  # a number of channels
#: A topic name, or '' for off: ROS 2 topic name rules (letters, digits, _, /, ~ and {}
#: substitutions; a token does not start with a digit).
_TOPIC = {
    'pattern': r'(~/|/)?[A-Za-z_{][A-Za-z0-9_{}]*(/[A-Za-z_{][A-Za-z0-9_{}]*)*|',
    'pattern_text': "a topic name (relative, ~/private or /absolute), or '' for off",
}
_NAME = {'pattern': r'[^\x00-\x1f]{0,256}', 'pattern_text': 'a name of up to 256 characters'}
#: The joints of a multi-damper node: each name is a parameter namespace (``fl.K_u``) and a
#: topic namespace (``fl/force``), so it is one token of both: a letter or _, then letters,
#: digits or _; at most MAX_JOINTS of them, none twice.
MAX_JOINTS = 256
_JOINTS = {
    'pattern': r'[A-Za-z_][A-Za-z0-9_]{0,63}',
    'pattern_text': f'distinct names of letters, digits and _ (not starting with a digit), at '
                    f'most {MAX_JOINTS}',
}


@dataclass(frozen=True)
class ModelParams:
    """
    Physical parameters (Table 1), initial values and the time step.

    Units are SI throughout.  Field names are the paper's symbols.
    """

    # -- oil ----------------------------------------------------------------
    rho: float = _p(
        0.835,
        'kg/m^3',
        'oil density rho (Table 1 prints 0.835; real damper oil is about 835)',
        'model',
        **_NONNEG,
    )
    mu: float = _p(0.0266, 'Pa s', 'oil dynamic viscosity mu', 'model', **_POS)
    C_d: float = _p(
        0.7,
        '1',
        'orifice flow coefficient C_d, (2.1)-(2.2)',
        'model',
        lo=0.0,
        hi=1.0,
        lo_open=True,
    )
    # -- main piston --------------------------------------------------------
    L_m: float = _p(0.01, 'm', 'main-piston thickness L_m (Table 1 L)', 'model', **_POS)
    A_m: float = _p(
        0.0016982271788061327, 'm^2', 'main-piston area A_m = (0.0465)^2 pi/4', 'model', **_POS
    )
    n_u: int = _p(
        2,
        '1',
        'tapered main-piston channels controlled by the upper sub-piston',
        'model',
        **_COUNT,
    )
    n_l: int = _p(
        2,
        '1',
        'tapered main-piston channels controlled by the lower sub-piston',
        'model',
        **_COUNT,
    )
    R_u0: float = _p(
        0.00155, 'm', 'upper channel radius at the piston bottom R_u0 (x~=0)', 'model', **_POS
    )
    R_u1: float = _p(
        0.0023,
        'm',
        'upper channel radius at the piston top R_u1 (x~=L_m); > R_u0',
        'model',
        **_POS,
    )
    R_l0: float = _p(
        0.00275, 'm', 'lower channel radius at the piston bottom R_l0 (x~=0)', 'model', **_POS
    )
    R_l1: float = _p(
        0.002, 'm', 'lower channel radius at the piston top R_l1 (x~=L_m); < R_l0', 'model', **_POS
    )
    t_u0: float = _p(
        0.00018,
        'm',
        'nominal upper channel gap t_u0, (2.12); <= min(R_u0, R_u1)',
        'model',
        **_NONNEG,
    )
    t_l0: float = _p(
        0.00018,
        'm',
        'nominal lower channel gap t_l0, (2.12); <= min(R_l0, R_l1)',
        'model',
        **_NONNEG,
    )
    C_m_max: float = _p(
        1.0e7,
        'N s/m',
        'hydraulic-lock cap on the main-piston viscous coefficient C_m (2.10) '
        'when both channels close',
        'model',
        **_POS,
    )
    # -- upper sub-piston ---------------------------------------------------
    M_u: float = _p(0.04, 'kg', 'upper sub-piston mass M_u, (2.7)', 'model', **_POS)
    K_u: float = _p(25240.0, 'N/m', 'upper spring stiffness K_u, (2.7)', 'model', **_POS)
    A_u: float = _p(
        0.0016982271788061327, 'm^2', 'upper sub-piston area A_u, (2.1)', 'model', **_POS
    )
    L_u: float = _p(
        0.001, 'm', 'upper sub-piston thickness L_u (tube length), (2.1)', 'model', **_POS
    )
    r_u: float = _p(0.0001, 'm', 'upper sub-piston tube radius r_u, (2.1)', 'model', **_POS)
    n_s_u: int = _p(
        16, '1', 'tube channels in the upper sub-piston (Table 1 n_s), (2.1)', 'model', **_COUNT
    )
    # -- lower sub-piston ---------------------------------------------------
    M_l: float = _p(0.04, 'kg', 'lower sub-piston mass M_l, (2.8)', 'model', **_POS)
    K_l: float = _p(25240.0, 'N/m', 'lower spring stiffness K_l, (2.8)', 'model', **_POS)
    A_l: float = _p(
        0.0016982271788061327, 'm^2', 'lower sub-piston area A_l, (2.1)', 'model', **_POS
    )
    L_l: float = _p(
        0.001, 'm', 'lower sub-piston thickness L_l (tube length), (2.1)', 'model', **_POS
    )
    r_l: float = _p(0.0001, 'm', 'lower sub-piston tube radius r_l, (2.1)', 'model', **_POS)
    n_s_l: int = _p(
        16, '1', 'tube channels in the lower sub-piston (Table 1 n_s), (2.1)', 'model', **_COUNT
    )
    # -- initial values (relative to u_m at the start) -----------------------
    u_u0: float = _p(
        0.0, 'm', 'initial upper sub-piston displacement relative to u_m at the start', 'initial'
    )
    v_u0: float = _p(0.0, 'm/s', 'initial upper sub-piston velocity', 'initial')
    u_l0: float = _p(
        0.0, 'm', 'initial lower sub-piston displacement relative to u_m at the start', 'initial'
    )
    v_l0: float = _p(0.0, 'm/s', 'initial lower sub-piston velocity', 'initial')
    # -- numerics -------------------------------------------------------------
    dt: float = _p(
        1.0e-4,
        's',
        'time step of the midpoint scheme (3.4); rounded to whole nanoseconds',
        'numerics',
        lo=1.0e-7,
        hi=0.1,
        read_only=True,
    )

    def __post_init__(self) -> None:
        validate(self)

    # -- helpers ------------------------------------------------------------
    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> 'ModelParams':
        """Build from a name->value mapping; names that are not model parameters are ignored."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in values.items() if k in names})

    def replace(self, **changes: Any) -> 'ModelParams':
        """Return a copy with some values changed (validated)."""
        return ModelParams.from_mapping({**self.as_dict(), **changes})

    def as_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @property
    def dt_ns(self) -> int:
        """Return the time step in integer nanoseconds (the grid the node and replays use)."""
        return max(1, round(self.dt * 1e9))


#: The displacement messages the node reads (``input_type``).
INPUT_TYPES = ('float64', 'joint_state')
#: What times a sample (``input_stamp``); see :mod:`damper_ros.core.stamps`.
INPUT_STAMPS = ('auto', 'clock', 'source', 'header', 'receipt')


@dataclass(frozen=True)
class NodeSettings:
    """Settings of ``damper_node`` that are not part of the model."""

    publish_rate: float = _p(
        1000.0,
        'Hz',
        'timer rate: the model is advanced and force/energies published once per tick',
        'node',
        lo=1.0,
        hi=20000.0,
        read_only=True,
    )
    max_substeps: int = _p(
        100,
        '1',
        'cap on model steps per tick; beyond it the tick is an overrun and '
        'the rest is carried (the model lags); a lag beyond input_timeout + '
        'max_substeps dt is dropped by a translation, or stepped through that many '
        'steps a tick where samples hold all of it (the node stalled, not the input) '
        'or u_m is held (stale input, up to 2 s)',
        'node',
        lo=1,
        hi=1_000_000,
    )
    input_timeout: float = _p(
        0.1,
        's',
        'input older than this is stale: u_m is held and diagnostics WARN',
        'node',
        lo=0.0,
        lo_open=True,
        hi=3600.0,
    )
    input_qos: str = _p(
        'reliable',
        '',
        'QoS of the displacement subscription',
        'node',
        choices=('reliable', 'sensor_data'),
        read_only=True,
    )
    input_depth: int = _p(
        10000,
        '1',
        'history depth of the displacement subscription (samples kept while '
        'the node is descheduled; only the latest one per tick is used)',
        'node',
        lo=1,
        hi=100_000,
        read_only=True,
    )
    max_displacement: float = _p(
        2.0, 'm', 'samples with abs(u_m) beyond this are rejected', 'node', **_POS
    )
    max_velocity: float = _p(
        20.0, 'm/s', 'samples implying a faster piston than this are rejected and counted (the '
        "rig's limit); 0 turns the check off", 'node', **_NONNEG
    )
    executor: str = _p(
        'events',
        '',
        'executor used by main(): events (rclpy.experimental.EventsExecutor, '
        'driven by a spin_once loop) or single_threaded',
        'node',
        choices=('single_threaded', 'events'),
        read_only=True,
    )
    step_on: str = _p(
        'timer',
        '',
        'what advances the model: timer (a tick at publish_rate) or input '
        '(every accepted sample steps by its own elapsed time and publishes at once)',
        'node',
        choices=('timer', 'input'),
        read_only=True,
    )
    timer_slack: float = _p(
        1.0e-6,
        's',
        "the timer slack of the node's threads (Linux: how late the kernel may end a timed "
        'wait, to batch wake-ups; its default, 50 us, delays every tick by up to that): set '
        'before the executor starts; 0 keeps the default',
        'node',
        lo=0.0,
        hi=0.01,
        read_only=True,
    )
    diagnostics_period: float = _p(
        1.0, 's', 'period of the /diagnostics status', 'node', lo=0.01, hi=60.0, read_only=True
    )
    energy_every: int = _p(
        1,
        '1',
        'publish energy/upper and energy/lower with every Nth force (1: with '
        'every one); force is published every tick',
        'node',
        lo=1,
        hi=1_000_000,
    )
    max_force: float = _p(
        0.0,
        'N',
        "the rig's force limit: a published force beyond it is clamped to it, counted and "
        'reported as ERROR; 0 turns it off (the default, so that it never hides a model defect)',
        'node',
        **_NONNEG,
    )

    input_type: str = _p(
        'float64',
        '',
        'the displacement message: float64 (std_msgs/Float64 on displacement) or joint_state '
        "(sensor_msgs/JointState on joint_states, as ros2_control's joint_state_broadcaster "
        'publishes it: position of joint_name, sampled at header.stamp)',
        'node',
        choices=INPUT_TYPES,
        read_only=True,
    )
    input_stamp: str = _p(
        'auto',
        '',
        "what times a sample: clock (the publisher's sample clock recovered from the DDS "
        'source stamps and sequence numbers), source (the source stamps), header '
        '(header.stamp, joint_state only), receipt (the arrival); auto: clock for float64, '
        'header for joint_state',
        'node',
        choices=INPUT_STAMPS,
        read_only=True,
    )
    input_rate: float = _p(
        0.0,
        'Hz',
        "the publisher's sample rate for input_stamp clock (0: estimated from the stamps)",
        'node',
        lo=0.0,
        hi=1.0e5,
        read_only=True,
    )
    joint_name: str = _p(
        '',
        '',
        "the JointState entry that is u_m ('': the message's only entry)",
        'node',
        read_only=True,
        **_NAME,
    )
    joint_names: tuple = _p(
        (),
        '',
        'N dampers in one node, one per JointState entry (empty: the single damper of '
        'joint_name): each its own model parameters as <joint>.<name> (e.g. fl.K_u) and its '
        'own <joint>/force, <joint>/energy/upper, <joint>/energy/lower; effort_topic carries '
        'the N efforts in this order',
        'node',
        read_only=True,
        **_JOINTS,
    )
    wrench_topic: str = _p(
        '',
        '',
        'publish geometry_msgs/WrenchStamped here, stamped with the model time of the force, '
        "the force on the rod (-F_d) on wrench_axis ('': off)",
        'node',
        read_only=True,
        **_TOPIC,
    )
    wrench_frame: str = _p(
        '', '', 'header.frame_id of the WrenchStamped', 'node', read_only=True, **_NAME
    )
    wrench_axis: str = _p(
        'z', '', 'the WrenchStamped force axis that carries -F_d', 'node',
        choices=('x', 'y', 'z'), read_only=True,
    )
    strict_parameters: bool = _p(
        False,
        '',
        'true: a parameter file key or -p override that names no parameter stops the node '
        '(exit 1) instead of a warning with the closest name',
        'node',
        read_only=True,
    )
    effort_topic: str = _p(
        '',
        '',
        'publish std_msgs/Float64MultiArray [-F_d] here, the effort command of a ros2_control '
        "forward command controller (e.g. /effort_controller/commands; '': off)",
        'node',
        read_only=True,
        **_TOPIC,
    )

    def __post_init__(self) -> None:
        for spec in NODE_SPECS:
            value = spec.check(getattr(self, spec.name))
            if spec.kind is tuple:  # a string array as ROS gives it (a list): a tuple
                object.__setattr__(self, spec.name, value)

    @property
    def stamp_mode(self) -> str:
        """Return the input_stamp in use: ``auto`` resolved by ``input_type``."""
        if self.input_stamp == 'auto':
            return 'header' if self.input_type == 'joint_state' else 'clock'
        return self.input_stamp

    @property
    def tick_ns(self) -> int:
        """Return the tick period, 1 / publish_rate, in integer ns (timer mode's grid)."""
        return max(1, round(1e9 / self.publish_rate))

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> 'NodeSettings':
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in values.items() if k in names})


def _specs(cls: type) -> tuple[Spec, ...]:
    out = []
    for f in fields(cls):
        meta = dict(f.metadata['spec'])
        kind = (
            {'float': float, 'int': int, 'str': str, 'bool': bool, 'tuple': tuple}[f.type]
            if isinstance(f.type, str) else f.type
        )
        out.append(Spec(name=f.name, kind=kind, **meta))
    return tuple(out)


#: Model parameters, initial values and dt, in declaration order.
MODEL_SPECS: tuple[Spec, ...] = _specs(ModelParams)
#: Node-only settings.
NODE_SPECS: tuple[Spec, ...] = _specs(NodeSettings)
#: Every parameter of the package, by name.
SPECS: dict[str, Spec] = {s.name: s for s in MODEL_SPECS + NODE_SPECS}
#: The model parameters each joint of ``joint_names`` has of its own (``<joint>.<name>``):
#: all but ``dt``, which the dampers share (they step together on one grid).
JOINT_SPECS: dict[str, Spec] = {s.name: s for s in MODEL_SPECS if s.name != 'dt'}


def joint_key(name: str, joints: Sequence[str]) -> Optional[tuple[str, Spec]]:
    """Return (joint, spec) of a per-joint parameter name ``<joint>.<name>`` (else None)."""
    joint, dot, rest = name.partition('.')
    if dot and joint in joints and rest in JOINT_SPECS:
        return joint, JOINT_SPECS[rest]
    return None


def check_joint_value(name: str, value: Any, joints: Sequence[str]) -> Any:
    """Check a per-joint value by its spec; the message names ``<joint>.<name>``."""
    _, spec = joint_key(name, joints)
    try:
        return spec.check(value)
    except ValueError as exc:
        raise ValueError(str(exc).replace(f"'{spec.name}'", f"'{name}'", 1)) from None


def joint_params(values: Mapping[str, Any], joints: Sequence[str]) -> list[ModelParams]:
    """
    Return each joint's ModelParams: the shared values under its own ``<joint>.<name>`` ones.

    Raises ValueError naming the joint's parameter (``fl.K_u``) when a joint's set is
    refused, by a value's range or by a rule between its parameters.
    """
    out = []
    for joint in joints:
        own = {name: values[f'{joint}.{name}'] for name in JOINT_SPECS
               if f'{joint}.{name}' in values}
        try:
            out.append(ModelParams.from_mapping({**values, **own}))
        except ValueError as exc:
            text = str(exc)
            for name in own:
                text = text.replace(f"parameter '{name}'", f"parameter '{joint}.{name}'")
            raise ValueError(f"joint '{joint}': {text}") from None
    return out


# ---------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------


def validate_value(name: str, value: Any) -> Any:
    """Check one value against its spec; raise ValueError naming parameter, value and range."""
    try:
        spec = SPECS[name]
    except KeyError:
        raise ValueError(f"unknown parameter '{name}'") from None
    return spec.check(value)


def validate(p: ModelParams) -> None:
    """
    Check every model parameter and the rules that relate several of them.

    Raises ValueError with a message naming the parameter, its value and the
    allowed range (or the rule it breaks).
    """
    for spec in MODEL_SPECS:
        spec.check(getattr(p, spec.name))
    # The paper's geometry (Section 2.2): the upper channel widens upward, the lower one narrows.
    if not p.R_u1 > p.R_u0:
        raise ValueError(
            f"parameter 'R_u1' = {p.R_u1!r} is out of range; allowed range "
            f"(R_u0, inf) = ({p.R_u0!r}, inf) m (the paper's geometry needs R_u1 > R_u0)"
        )
    if not p.R_l1 < p.R_l0:
        raise ValueError(
            f"parameter 'R_l1' = {p.R_l1!r} is out of range; allowed range "
            f"(0, R_l0) = (0, {p.R_l0!r}) m (the paper's geometry needs R_l1 < R_l0)"
        )
    # The domain of the tapered-channel formulas (2.5): 0 <= t <= min(R_0, R_1).
    for side in ('u', 'l'):
        R0, R1 = getattr(p, f'R_{side}0'), getattr(p, f'R_{side}1')
        t_max = min(R0, R1)
        t0 = getattr(p, f't_{side}0')
        if t0 > t_max:
            raise ValueError(
                f"parameter 't_{side}0' = {t0!r} is out of range; allowed range "
                f'[0, min(R_{side}0, R_{side}1)] = [0, {t_max!r}] m'
            )
        # initial gap, (2.12), with the initial relative displacement
        u0 = getattr(p, f'u_{side}0')
        gap = t0 + (R1 - R0) / p.L_m * u0
        if not (0.0 <= gap <= t_max):
            lo_u, hi_u = sorted(((0.0 - t0) * p.L_m / (R1 - R0), (t_max - t0) * p.L_m / (R1 - R0)))
            raise ValueError(
                f"parameter 'u_{side}0' = {u0!r} is out of range; allowed range "
                f'[{lo_u!r}, {hi_u!r}] m (it puts the initial gap t_{side} = {gap!r} m '
                f'outside [0, {t_max!r}] m)'
            )


def validate_settings(p: ModelParams, s: NodeSettings) -> None:
    """Rules that relate node settings to the model and to each other (raise ValueError)."""
    if s.input_stamp == 'header' and s.input_type != 'joint_state':
        raise ValueError(
            "parameter 'input_stamp' = 'header' is not allowed with input_type = "
            f'{s.input_type!r}; allowed: auto, clock, source, receipt (a std_msgs/Float64 '
            'has no header)'
        )
    if s.input_type == 'joint_state' and s.input_stamp in ('clock', 'source'):
        raise ValueError(
            f"parameter 'input_stamp' = {s.input_stamp!r} is not allowed with input_type = "
            "'joint_state'; allowed: auto, header, receipt (a JointState says when it was sampled)"
        )
    if s.joint_names and s.input_type != 'joint_state':
        raise ValueError(
            f"parameter 'joint_names' = {list(s.joint_names)!r} is not allowed with input_type = "
            f'{s.input_type!r}; the joints are the entries of a JointState (input_type '

            "'joint_state')")
    if s.joint_names and s.joint_name:
        raise ValueError(
            f"parameter 'joint_name' = {s.joint_name!r} is not allowed with joint_names set; "
            "allowed: '' (joint_names names every joint)")
    need = math.ceil(s.tick_ns / p.dt_ns - 1e-9)
    if s.max_substeps < need:
        raise ValueError(
            f"parameter 'max_substeps' = {s.max_substeps!r} is out of range; allowed range "
            f'[{need}, 1000000] (one tick at publish_rate = {s.publish_rate!r} Hz needs '
            f'{need} steps of dt = {p.dt!r} s)'
        )


# ---------------------------------------------------------------------------
# Changes that only a later change makes consistent
# ---------------------------------------------------------------------------

#: Pending changes that no later change has made consistent are reverted after this long,
#: s: ``ros2 param load`` sets a file's parameters one after another within milliseconds, so a
#: set still inconsistent after seconds will not become consistent by itself.
PENDING_TIMEOUT_S = 10.0


class Offer(NamedTuple):
    """What :meth:`PendingParameters.offer` did with a change."""

    accepted: bool  # False: a value outside its own range (refused, with ``reason``)
    reason: Optional[str]  # the refusal, or the rule that keeps the change pending
    applied: Optional[dict]  # the whole new consistent set, once the change completes it


class PendingParameters:
    """
    The consistent parameter set in force, and the changes that wait for their partners.

    A change is checked value by value against its spec (outside its range: refused at
    once).  If the set it makes breaks a rule between parameters (``R_u0 < R_u1``, ...), it
    is kept as *pending*: the model keeps the last consistent set, and the whole set applies
    at once when a later change makes it consistent.  ``ros2 param load`` sets a file's
    parameters one at a time, so a file that is consistent as a whole is taken in any order.
    After ``PENDING_TIMEOUT_S`` the pending changes are dropped (:meth:`expire`).
    """

    def __init__(self, values: Mapping[str, Any]) -> None:
        self.applied: dict[str, Any] = dict(values)
        self.pending: dict[str, Any] = {}
        self.since: Optional[float] = None
        self.rule: Optional[str] = None

    def offer(self, changes: Mapping[str, Any], now_s: float) -> Offer:
        """Take ``changes`` (name -> value) at ``now_s``; see the class docstring."""
        checked = {}
        for name, value in changes.items():
            try:
                checked[name] = validate_value(name, value)
            except ValueError as exc:
                return Offer(False, str(exc), None)
        candidate = {**self.applied, **self.pending, **checked}
        try:
            validate_settings(ModelParams.from_mapping(candidate),
                              NodeSettings.from_mapping(candidate))
        except ValueError as exc:
            self.pending.update(checked)
            self.since = now_s if self.since is None else self.since
            self.rule = str(exc)
            return Offer(True, self.rule, None)
        self.applied, self.pending, self.since, self.rule = candidate, {}, None, None
        return Offer(True, None, dict(candidate))

    def status(self) -> Optional[str]:
        """Return the pending changes and the rule they wait on (None: nothing pending)."""
        if not self.pending:
            return None
        values = ', '.join(f'{k} = {v!r}' for k, v in sorted(self.pending.items()))
        return f'pending: {values}: {self.rule} (the model keeps the last consistent set)'

    def expire(self, now_s: float) -> Optional[tuple[str, dict]]:
        """Drop pending changes older than the timeout; return (the line, the values restored)."""
        if self.since is None or now_s - self.since < PENDING_TIMEOUT_S:
            return None
        restored = {k: self.applied[k] for k in self.pending}
        line = (f'{self.status()}: refused after {PENDING_TIMEOUT_S:g} s without the change '
                'that makes it consistent; restored ' + ', '.join(
                    f'{k} = {v!r}' for k, v in sorted(restored.items())))
        self.pending, self.since, self.rule = {}, None, None
        return line, restored


# ---------------------------------------------------------------------------
# The ROS 2 parameter file
# ---------------------------------------------------------------------------


def default_parameter_file() -> str:
    """Path of the package's ``config/damper.yaml`` (source tree, or the installed share dir)."""
    package = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # damper_ros/
    candidates = [os.path.join(os.path.dirname(package), 'config', 'damper.yaml')]
    try:  # installed in a ROS workspace
        from ament_index_python.packages import get_package_share_directory  # noqa: PLC0415

        candidates.append(
            os.path.join(get_package_share_directory('damper_ros'), 'config', 'damper.yaml')
        )
    except Exception:  # noqa: BLE001 - ament_index missing or package not installed
        pass
    for path in candidates:
        if os.path.isfile(path):
            return path
    return candidates[0]


def markdown_table() -> str:
    """Return the parameter reference as a Markdown table (docs/PARAMETERS.md)."""
    rows = [
        '| name | type | default | unit | allowed | description |',
        '|---|---|---|---|---|---|',
    ]
    for s in SPECS.values():
        kind = {float: 'double', int: 'integer', str: 'string', bool: 'boolean',
                tuple: 'string array'}[s.kind]
        ro = ' (read-only)' if s.read_only else ''
        rows.append(
            f"| `{s.name}` | {kind} | `{s.default!r}` | {s.unit if s.unit != '1' else '-'} "
            f'| {s.range_text()} | {s.description}{ro} |'
        )
    return '\n'.join(rows) + '\n'


def _yaml_number(value: Any) -> str:
    """Return a number as YAML: a float keeps its point (YAML 1.1 reads ``1e-06`` as text)."""
    text = repr(value)
    if isinstance(value, float) and 'e' in text and '.' not in text:
        text = text.replace('e', '.0e', 1)
    return text


def yaml_text(node_name: str = NODE_NAME) -> str:
    """Return a complete parameter file with every default (config/damper.yaml)."""
    lines = [f'{node_name}:', '  ros__parameters:']
    group = None
    for s in SPECS.values():
        if s.group != group:
            group = s.group
            lines.append(f'    # --- {group} ---')
        value = (f'"{s.default}"' if s.kind is str
                 else str(s.default).lower() if s.kind is bool
                 else '[' + ', '.join(s.default) + ']' if s.kind is tuple
                 else _yaml_number(s.default))
        unit = f' [{s.unit}]' if s.unit not in ('', '1') else ''
        lines.append(f'    {s.name}: {value}  # {s.description}{unit}')
    return '\n'.join(lines) + '\n'


if __name__ == '__main__':  # pragma: no cover - doc generator
    import sys

    if '--yaml' in sys.argv:
        sys.stdout.write(yaml_text())
    else:
        sys.stdout.write(markdown_table())
