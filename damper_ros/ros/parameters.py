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

from typing import Any, Optional

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..core.params import ModelParams, NodeSettings, Spec, SPECS, validate_settings

__all__ = [
    'check_parameters',
    'descriptor',
    'ParameterStartupError',
    'warn_foreign_parameter_files',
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
    )
    if spec.closed_range and spec.kind is float:
        d.floating_point_range = [
            FloatingPointRange(from_value=float(spec.lo), to_value=float(spec.hi))
        ]
    elif spec.closed_range and spec.kind is int:
        d.integer_range = [IntegerRange(from_value=int(spec.lo), to_value=int(spec.hi), step=1)]
    return d


def check_parameters(
    parameters: list[Parameter], current: Optional[dict[str, Any]]
) -> tuple[SetParametersResult, Optional[str]]:
    """
    Check changes with the core's rules; return the result and the refusal's reason, if any.

    Each value is checked against its spec; with ``current`` (the node's values; None while
    declaring, when single values are checked) the whole resulting set is checked too.
    """
    changes = {}
    for p in parameters:
        if p.name not in SPECS:
            continue  # e.g. use_sim_time, qos overrides: not ours
        try:
            changes[p.name] = SPECS[p.name].check(p.value)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc)), str(exc)
    if current is None or not changes:
        return SetParametersResult(successful=True), None
    candidate = {**current, **changes}
    try:
        model, node = ModelParams.from_mapping(candidate), NodeSettings.from_mapping(candidate)
        validate_settings(model, node)
    except ValueError as exc:
        return SetParametersResult(successful=False, reason=str(exc)), str(exc)
    return SetParametersResult(successful=True), None


def warn_foreign_parameter_files(argv: list[str], node: Node) -> None:
    """Warn about a parameter file with no section for the node: ROS silently ignores it."""
    import yaml  # noqa: PLC0415

    files = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == '--params-file']
    name = node.get_name()
    for path in files:
        try:
            with open(path, encoding='utf-8') as fh:
                keys = list(yaml.safe_load(fh) or {})
        except (OSError, yaml.YAMLError, TypeError):
            continue  # rcl has already refused what it cannot read
        if not any('*' in str(k) or str(k).rstrip('/').split('/')[-1] == name for k in keys):
            node.get_logger().warning(
                f"parameter file {path} has no section for node '{name}' (keys: "
                f"{', '.join(map(str, keys)) or 'none'}): ROS ignores it; defaults are used"
            )
