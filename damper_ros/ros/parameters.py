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


"""The node's ROS parameters: descriptors from the core's specs, the set-time check, files."""

from __future__ import annotations

from typing import Any, Callable, Optional

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import ParameterException
from rclpy.parameter import Parameter

from ..core.paramfile import (
    ParameterFile, ParameterFileError, read_parameter_file, section_warnings,
)
from ..core.params import (
    check_joint_value, joint_key, joint_params, JOINT_SPECS, ModelParams, NodeSettings, Offer,
    PendingParameters, Spec, SPECS, validate_settings,
)
from ..core.stream import OK, WARN

__all__ = [
    'ParameterBinding',
    'argument_error',
    'check_parameter_files',
    'loaded_text',
    'override_warnings',
    'check_parameters',
    'descriptor',
    'first_line',
    'ParameterStartupError',
    'section_warnings',
]


class ParameterStartupError(RuntimeError):
    """Start-up parameters refused; the message names parameter, value and range."""


def descriptor(spec: Spec) -> ParameterDescriptor:
    """Return the ROS descriptor of a parameter: description, unit, range, read-only."""
    unit = f' [{spec.unit}]' if spec.unit not in ('', '1') else ''
    d = ParameterDescriptor(
        description=f'{spec.description}{unit}',
        additional_constraints=f'allowed: {spec.range_text()}',
        read_only=spec.read_only,
        # a string array's default is empty, which rclpy would type as a byte array: the
        # spec checks the type instead
        dynamic_typing=spec.kind is tuple,
    )
    if spec.closed_range and spec.kind is float:
        d.floating_point_range = [
            FloatingPointRange(from_value=float(spec.lo), to_value=float(spec.hi))
        ]
    elif spec.closed_range and spec.kind is int:
        d.integer_range = [IntegerRange(from_value=int(spec.lo), to_value=int(spec.hi), step=1)]
    return d


def ros_value(spec: Spec, value: Any) -> Any:
    """Return a parameter's value as the specs take it (a string array as a tuple)."""
    if spec.kind is tuple:
        return () if value is None else tuple(value) if isinstance(value, list) else value
    return value


def check_parameters(
    parameters: list[Parameter], current: Optional[dict[str, Any]], joints: tuple = ()
) -> tuple[SetParametersResult, Optional[str]]:
    """
    Check changes with the core's rules; return the result and the refusal's reason, if any.

    Each value is checked against its spec (a joint's ``<joint>.<name>`` against ``name``'s);
    with ``current`` (the node's values; None while declaring, when single values are
    checked) the whole resulting set is checked too.
    """
    changes = {}
    for p in parameters:
        try:
            if p.name in SPECS:
                changes[p.name] = SPECS[p.name].check(ros_value(SPECS[p.name], p.value))
            elif joint_key(p.name, joints):
                check_joint_value(p.name, p.value, joints)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc)), str(exc)
    if current is None or not changes:
        return SetParametersResult(successful=True), None
    candidate = {**current, **changes}
    try:
        model, node = ModelParams.from_mapping(candidate), NodeSettings.from_mapping(candidate)
        validate_settings(model, node)
    except ValueError as exc:
        # each value passed its own range: a rule between parameters, checked against the
        # values in force; ros2 param load sets a file's parameters one at a time
        reason = (
            f'{exc}; checked against the current values of the others: set them in one '
            'set_parameters call (ros2 param set/load set one at a time), or change the '
            'other first'
        )
        return SetParametersResult(successful=False, reason=reason), reason
    return SetParametersResult(successful=True), None


def first_line(exc: BaseException) -> str:
    """Return the first line of an exception's message (rcl's carry a whole trace)."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def params_files(argv: list[str]) -> list[str]:
    """Return the ``--params-file`` arguments of a command line."""
    return [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == '--params-file']


class ParameterBinding:
    """
    The node's parameters: declared from :data:`SPECS`, checked by the core's rules, applied.

    While declaring, each value is checked against its spec (the file's values included);
    after start-up a change that breaks only a rule between parameters waits as pending
    (:class:`~damper_ros.core.params.PendingParameters`) and applies with its partners, or is
    undone after ``PENDING_TIMEOUT_S`` (:meth:`expire`); a value out of its range is refused
    with the reason.  ``apply(values, model_changed)`` puts a consistent set in force;
    ``events(level, line)`` reports.
    """

    def __init__(self, node: Any, apply: Callable[[dict, bool], None],
                 events: Callable[[int, str], None], clock: Callable[[], float]) -> None:
        self.node, self._apply_to, self.events, self._clock = node, apply, events, clock
        self._declaring = True
        self._refusal: Optional[str] = None  # the reason of the last refusal while declaring
        self._offer = None
        self._restoring = False
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)
        try:
            self._declare()
        except ParameterStartupError:
            self.release()  # a managed node configures again with a binding of its own
            raise

    def _declare_one(self, name: str, spec: Spec, default: Any) -> None:
        if self.node.has_parameter(name):  # a managed node configured before
            return
        try:
            self.node.declare_parameter(
                name, list(default) if spec.kind is tuple else default, descriptor(spec))
        except ParameterException as exc:  # refused by _on_set, or by rclpy (type, range)
            raise ParameterStartupError(
                self._refusal or (f"parameter '{name}': {exc}; allowed: {spec.range_text()}")
            ) from None

    def _declare(self) -> None:
        self.joints: tuple = ()
        for spec in SPECS.values():
            self._declare_one(spec.name, spec, spec.default)
        values = self.values()
        try:
            self.params = ModelParams.from_mapping(values)
            self.settings = NodeSettings.from_mapping(values)
            validate_settings(self.params, self.settings)
        except ValueError as exc:
            raise ParameterStartupError(str(exc)) from None
        # each joint's model parameters, <joint>.<name>, from the shared values
        self.joints = self.settings.joint_names
        for joint in self.joints:
            for name, spec in JOINT_SPECS.items():
                self._declare_one(f'{joint}.{name}', spec, values[name])
        self._declaring = False
        values = self.values()
        try:
            self.joint_params = joint_params(values, self.joints)
        except ValueError as exc:
            raise ParameterStartupError(str(exc)) from None
        # the consistent set in force, and changes waiting for their partners (ros2 param
        # load sets one at a time)
        self.pending = PendingParameters(values)
        self.in_force = dict(values)
        self.sim_time = bool(self.node.get_parameter('use_sim_time').value)

    def release(self) -> None:
        """
        Drop the callbacks (a managed node's cleanup); the parameters stay declared.

        ROS 2 cannot undeclare a read-only parameter, so a binding made again (the next
        ``configure``) takes the declared parameters' current values and declares the rest.
        """
        self.node.remove_on_set_parameters_callback(self._on_set)
        self.node.remove_post_set_parameters_callback(self._post_set)

    def names(self) -> list[str]:
        """Return the names of every damper_ros parameter of the node (the joints' included)."""
        return list(SPECS) + [f'{j}.{name}' for j in self.joints for name in JOINT_SPECS]

    def values(self) -> dict[str, Any]:
        """Return the node's values of every damper_ros parameter."""
        out = {}
        for name in self.names():
            spec = SPECS.get(name) or JOINT_SPECS[name.partition('.')[2]]
            out[name] = ros_value(spec, self.node.get_parameter(name).value)
        return out

    def _on_set(self, parameters: list[Parameter]) -> SetParametersResult:
        if self._declaring:
            result, self._refusal = check_parameters(parameters, None, self.joints)
            return result
        self._offer = None
        if self.joints:
            return self._on_set_joints(parameters)
        changes = {p.name: p.value for p in parameters if p.name in SPECS}
        if not changes:
            return SetParametersResult(successful=True)
        self._offer = self.pending.offer(changes, self._clock())
        return SetParametersResult(successful=self._offer.accepted,
                                   reason=self._offer.reason or '')

    def _on_set_joints(self, parameters: list[Parameter]) -> SetParametersResult:
        """
        With ``joint_names``: a joint's change is checked with its joint's other values at once.

        The shared model parameters are every joint's default at start-up; a change of one is
        refused (the joints' own parameters are the model).  No change waits for partners
        here: a value that breaks a rule between a joint's parameters is refused with the rule.
        """
        changes = {}
        for p in parameters:
            name = p.name
            if name in SPECS and SPECS[name].group != 'node':
                reason = (f"parameter '{name}': with joint_names the model parameters are per "
                          f"joint; set '{self.joints[0]}.{name}' (one per joint)")
                return SetParametersResult(successful=False, reason=reason)
            if name in SPECS or joint_key(name, self.joints):
                changes[name] = p.value
        if not changes:
            return SetParametersResult(successful=True)
        candidate = {**self.in_force, **changes}
        try:
            for name, value in changes.items():
                if name in SPECS:
                    candidate[name] = SPECS[name].check(value)
                else:
                    check_joint_value(name, value, self.joints)
            params = joint_params(candidate, self.joints)
            validate_settings(params[0], NodeSettings.from_mapping(candidate))
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._offer = Offer(True, None, candidate)
        self.pending.applied = dict(candidate)
        return SetParametersResult(successful=True)

    def _post_set(self, parameters: list[Parameter]) -> None:
        """Apply a consistent set: node settings at once, physics from the next tick."""
        for p in parameters:
            if p.name == 'use_sim_time':
                self.sim_time = bool(p.value)
        offer, self._offer = self._offer, None
        if self._declaring or offer is None or self._restoring:
            return
        if offer.applied is None:
            self.events(WARN, self.pending.status())
            return
        values = offer.applied
        names = sorted(n for n in values if values[n] != self.in_force.get(n))
        old, self.in_force = self.in_force, dict(values)
        if self.joints:
            self.joint_params = joint_params(values, self.joints)
        self._apply_to(values, any(values[n] != old.get(n) for n in values
                                   if n not in SPECS or SPECS[n].group != 'node'))
        if names:
            self.events(OK, 'parameters changed: ' + ', '.join(
                f'{n} = {values[n]!r}' for n in names))

    def expire(self) -> None:
        """Restore the parameters of pending changes that stayed inconsistent too long."""
        expired = self.pending.expire(self._clock())
        if expired is None:
            return
        line, restored = expired
        self._restoring = True
        try:
            self.node.set_parameters([Parameter(k, value=v) for k, v in restored.items()])
        finally:
            self._restoring = False
        self.events(WARN, line)


#: The parameter files of a command line, read and checked.
ParameterFiles = list[ParameterFile]


def check_parameter_files(argv: list[str]) -> ParameterFiles:
    """
    Read the ``--params-file`` files before rcl does (:mod:`damper_ros.core.paramfile`).

    Raises ParameterStartupError with the reader's one line where rcl would refuse the file
    with a long trace.  The files go to :func:`section_warnings` once the node exists.
    """
    try:
        return [read_parameter_file(path) for path in params_files(argv)]
    except ParameterFileError as exc:
        raise ParameterStartupError(str(exc)) from None


#: ROS arguments a user may put before --ros-args by mistake (they mean nothing there).
ROS_FLAGS = ('--params-file', '-p', '--param', '-r', '--remap', '-e', '--enclave',
             '--log-level')


def argument_error(own: list[str]) -> Optional[str]:
    """
    Return the one line for arguments before ``--ros-args`` that damper_node does not know.

    damper_node takes only ``-h``/``--help`` of its own; everything else is a ROS argument and
    goes after ``--ros-args``.  Silently ignoring ``--params-file FILE`` there would run the
    node on its defaults.
    """
    unknown = [a for a in own if a not in ('-h', '--help')]
    if not unknown:
        return None
    first = unknown[0]
    if first in ROS_FLAGS:
        rest = ' '.join(unknown)
        return (f'unknown argument {first!r}: ROS arguments go after --ros-args '
                f"(did you mean 'damper_node --ros-args {rest}'?)")
    return (f'unknown argument {first!r}: damper_node takes only -h of its own, ROS arguments '
            'go after --ros-args (damper_node -h lists them)')


def override_names(argv: list[str]) -> list[str]:
    """Return the parameter names of the ``-p NAME:=VALUE`` overrides of a command line."""
    names = []
    if '--ros-args' not in argv:
        return names
    ros = argv[argv.index('--ros-args') + 1:]
    for flag, arg in zip(ros, ros[1:]):
        if flag in ('-p', '--param') and ':=' in arg:
            name = arg.split(':=', 1)[0]
            names.append(name.rsplit(':', 1)[-1])  # node:name:=value applies to one node
    return names


def check_strict(unknown: list[str], strict: bool) -> None:
    """Raise the start-up error of the first unknown parameter name when ``strict_parameters``."""
    if unknown and strict:
        first = unknown[0].replace(' (ignored)', '')
        raise ParameterStartupError(f'{first} (strict_parameters is true)')


def override_warnings(argv: list[str], joints: tuple = ()) -> list[str]:
    """Return a warning for each ``-p`` override that names no parameter (closest named)."""
    import difflib  # noqa: PLC0415

    out = []
    known = set(SPECS) | {'use_sim_time'}
    for name in override_names(argv):
        if name.split('.')[0] in known or joint_key(name, joints):
            continue
        close = difflib.get_close_matches(name, SPECS, n=1)
        hint = f"; did you mean '{close[0]}'?" if close else ''
        out.append(f'-p {name}: unknown parameter (ignored){hint}')
    return out


def loaded_text(files: ParameterFiles, argv: list[str]) -> str:
    """Return the log line that says where the node's parameters come from."""
    parts = [f'{pf.path} ({pf.keys()})' for pf in files]
    overrides = override_names(argv)
    text = 'parameters: ' + ('; '.join(parts) if parts else 'the defaults (no --params-file)')
    if overrides:
        text += '; -p ' + ', '.join(overrides)
    return text
