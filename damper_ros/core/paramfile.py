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
The one reader of ROS 2 parameter files: the node's checks and every tool's values.

A file is a mapping of node keys to sections ``{ros__parameters: {name: value}}``, keys
nested as namespaces (``rig: front_left: damper_node: ros__parameters:``) or written whole
(``/rig/front_left/damper_node:``), with rcl's wildcards: ``*`` is one name component,
``**`` any number (``/**:`` applies to every node).  A section applies to a node when its key
matches the node's fully qualified name; all the sections that apply are taken, in file
order, a later value of a parameter over an earlier one (rcl's rule).

What is refused (:class:`ParameterFileError`, one line naming the file): a missing file, a
directory, text that is not UTF-8 or not YAML, anything but a mapping of node sections, a key
beside ``ros__parameters``, a ``use_sim_time`` that is not a boolean, more than
``MAX_FILE_PARAMETERS`` parameters, and (for the values a tool takes) a value of the wrong
type or out of its range, or values that break a rule between parameters.  What is warned
of: a key given twice (the last one is used), a file with no section for the node (the
defaults are used, as ROS does), an unknown parameter (with the closest known name).  A
warning is an error when the file sets ``strict_parameters: true``, for the node and the
tools alike.  Floats are read by YAML 1.2's rule (``1e-4`` is a float), as rcl does.
"""

from __future__ import annotations

import difflib
import re
from typing import Any, NamedTuple, Optional, Sequence

from .files import input_problem
from .params import joint_key, ModelParams, NODE_NAME, NodeSettings, SPECS, validate_settings

__all__ = [
    'applies',
    'flat',
    'load_parameter_file',
    'MAX_FILE_PARAMETERS',
    'ParameterFile',
    'ParameterFileError',
    'read_parameter_file',
    'section_warnings',
    'tool_node',
    'values_for',
]

#: More parameters than this in one file is not a damper_ros parameter file (rcl would take
#: many seconds to parse it, uninterruptibly).
MAX_FILE_PARAMETERS = 10_000
#: Parameters of every rclpy node: known, and not damper_ros's.
NOT_OURS = ('use_sim_time', 'qos_overrides', 'start_type_description_service')


class ParameterFileError(ValueError):
    """A parameter file that cannot be used; the message names the file and the problem."""


class ParameterFile(NamedTuple):
    """A parameter file read and checked: its node sections and its duplicate keys."""

    path: str
    sections: list  # [(node key, {name: value})], in file order
    duplicates: list  # [(key, line of the one used)]

    def keys(self) -> str:
        """Return the node keys, for a message."""
        return ', '.join(k for k, _ in self.sections) or 'no sections'

    def notes(self) -> list[str]:
        """Return a warning for each key given twice."""
        return [f"parameter file {self.path}: '{key}' is given twice (line {line} is the one "
                'used)' for key, line in self.duplicates]


def _loader_class() -> type:
    """Return a SafeLoader that reads ``1e-4`` as a float and records duplicate keys."""
    import yaml  # noqa: PLC0415 - only the reader needs PyYAML

    class Loader(yaml.SafeLoader):
        duplicates: list = []

        def construct_mapping(self, node, deep=False):
            seen = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=True)
                if key in seen:
                    self.duplicates.append((key, key_node.start_mark.line + 1))
                seen.add(key)
            return super().construct_mapping(node, deep)

    Loader.add_implicit_resolver(
        'tag:yaml.org,2002:float',
        re.compile(r'^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$'),
        list('-+0123456789'),
    )
    Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG,
                           Loader.construct_mapping)
    return Loader


_LOADER: list = []  # the loader class, made on first use


def _kind(value: Any) -> str:
    if value is None:
        return 'empty'
    return {list: 'a list', str: 'a string', int: 'a number', float: 'a number',
            bool: 'a boolean'}.get(type(value), type(value).__name__)


def _error(path: str, what: str) -> ParameterFileError:
    return ParameterFileError(f'parameter file {path}: {what}')


def _document(path: str) -> tuple[Any, list]:
    import yaml  # noqa: PLC0415

    problem = input_problem(path)
    if problem:
        raise _error(path, 'not found' if problem == 'no such file' else problem)
    if not _LOADER:
        _LOADER.append(_loader_class())
    try:
        with open(path, encoding='utf-8') as fh:
            ld = _LOADER[0](fh)
            ld.duplicates = []
            try:
                return ld.get_single_data(), ld.duplicates
            finally:
                ld.dispose()
    except FileNotFoundError:
        raise _error(path, 'not found') from None
    except OSError as exc:
        raise _error(path, exc.strerror or str(exc)) from None
    except UnicodeDecodeError:
        raise _error(path, 'not text (UTF-8)') from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark is not None else ''
        problem = getattr(exc, 'problem', None) or str(exc).strip().splitlines()[0]
        raise _error(path, f'not valid YAML{where}: {problem}') from None


def _sections(doc: Any, path: str) -> list:
    """Return ``(node key, ros__parameters)`` of each section, checked as rcl checks them."""
    if not isinstance(doc, dict):
        raise _error(path, "expected a mapping '<node name>: ros__parameters: ...', found "
                           f'{_kind(doc)}')
    out = []

    def walk(mapping: dict, prefix: str) -> None:
        for key, value in mapping.items():
            name = f'{prefix}/{key}'.replace('//', '/') if prefix else str(key)
            if key == 'ros__parameters':
                if len(mapping) > 1:
                    others = ', '.join(repr(k) for k in mapping if k != 'ros__parameters')
                    raise _error(path, f"section '{prefix}' has {others} beside "
                                       "'ros__parameters'")
                if not isinstance(value, dict):
                    raise _error(path, f"'ros__parameters' of '{prefix}' is {_kind(value)}, "
                                       'not a mapping of parameter names to values')
                out.append((prefix, value))
            elif isinstance(value, dict):
                walk(value, name)
            else:
                raise _error(path, f"'{name}' is {_kind(value)}; expected a node section "
                                   "with 'ros__parameters:'")

    walk(doc, '')
    return out


def flat(params: dict, prefix: str = '') -> dict:
    """Return nested parameter namespaces flattened to dotted names."""
    out = {}
    for k, v in params.items():
        name = f'{prefix}.{k}' if prefix else str(k)
        if isinstance(v, dict):
            out.update(flat(v, name))
        else:
            out[name] = v
    return out


def read_parameter_file(path: str) -> ParameterFile:
    """Read and check one parameter file; raise :class:`ParameterFileError` (one line)."""
    doc, duplicates = _document(path)
    sections = _sections(doc, path)
    count = sum(len(flat(p)) for _, p in sections)
    if count > MAX_FILE_PARAMETERS:
        raise _error(path, f'{count} parameters; more than {MAX_FILE_PARAMETERS} is not a '
                           'parameter file for damper_node')
    for key, params in sections:
        value = params.get('use_sim_time', False)
        if not isinstance(value, bool):
            raise _error(path, f"parameter 'use_sim_time' = {value!r} in section '{key}' has "
                               f'type {_kind(value)[2:]}; expected a boolean (true or false)')
    return ParameterFile(path, sections, duplicates)


def applies(key: str, fqn: str) -> bool:
    """Return True if a file's node key applies to the node ``fqn`` (rcl's ``*`` and ``**``)."""
    key = '/' + key.lstrip('/')
    pattern = ''.join(
        '.*' if part == '**' else '[^/]*' if part == '*' else re.escape(part)
        for part in re.split(r'(\*\*|\*)', key)
    )
    return re.fullmatch(pattern, fqn) is not None


def section_warnings(files: Sequence[ParameterFile], fqn: str,
                     joints: Sequence[str] = ()) -> list[str]:
    """
    Return the warnings of the files for the node ``fqn`` (whose ``joint_names`` are ``joints``).

    Keys given twice; a file none of whose sections applies to the node (ROS then ignores it
    silently: a namespaced node matches only its full name); unknown parameters in the
    sections that apply, with the closest known name.
    """
    out = []
    known = set(SPECS) | set(NOT_OURS)
    for pf in files:
        out += pf.notes()
        applying = [(k, p) for k, p in pf.sections if applies(k, fqn)]
        if not applying:
            out.append(
                f'parameter file {pf.path} has no section for {fqn} (keys: {pf.keys()}): ROS '
                f"ignores it and the defaults are used; key it '{fqn}:' or '/**:'"
            )
        for key, params in applying:
            for name in flat(params):
                if name.split('.')[0] in known or joint_key(name, joints):
                    continue
                close = difflib.get_close_matches(name, SPECS, n=1)
                hint = f"; did you mean '{close[0]}'?" if close else ''
                out.append(f"parameter file {pf.path}: unknown parameter '{name}' in section "
                           f"'{key}' (ignored){hint}")
    return out


def values_for(files: Sequence[ParameterFile], fqn: str) -> dict[str, Any]:
    """
    Return damper_ros's parameters the files give the node ``fqn``, each checked by its spec.

    Every section that applies, in order (a later value over an earlier one); values of
    parameters that are not damper_ros's are left out (:func:`section_warnings` names them).
    """
    values: dict[str, Any] = {}
    for pf in files:
        for key, params in pf.sections:
            if not applies(key, fqn):
                continue
            for name, value in params.items():
                if name in SPECS:
                    try:
                        values[name] = SPECS[name].check(value)
                    except ValueError as exc:
                        raise _error(pf.path, f"{exc} (section '{key}')") from None
    return values


def tool_node(files: Sequence[ParameterFile], node: Optional[str] = None) -> str:
    """
    Return the fully qualified node name whose parameters a tool takes from the files.

    ``node`` if given (``--node``, with or without its leading ``/``); else the one node the
    files name in full (no wildcard: ``/rig/front_left/damper_node:``), else
    ``/damper_node``.  Files naming several nodes need ``node``.
    """
    if node:
        return '/' + node.lstrip('/')
    named = sorted({'/' + k.lstrip('/') for pf in files for k, _ in pf.sections if '*' not in k})
    if len(named) > 1:
        path = files[0].path if len(files) == 1 else ', '.join(pf.path for pf in files)
        raise ParameterFileError(f'parameter file {path}: sections for {len(named)} nodes '
                                 f"({', '.join(named)}); name one with --node")
    return named[0] if named else '/' + NODE_NAME


def load_parameter_file(path: str, node: Optional[str] = None) -> tuple[dict, list[str]]:
    """
    Return the parameters a parameter file gives a node, and the warnings (as the node's).

    ``node``: the fully qualified node name (:func:`tool_node` picks it by default).  The
    values are checked together (:class:`ModelParams`, :func:`validate_settings`); the
    warnings are errors if the file sets ``strict_parameters: true``.
    """
    files = [read_parameter_file(path)]
    fqn = tool_node(files, node)
    values = values_for(files, fqn)
    warnings = section_warnings(files, fqn, values.get('joint_names', ()))
    if warnings and values.get('strict_parameters'):
        raise ParameterFileError(warnings[0].replace(' (ignored)', '')
                                 + ' (strict_parameters is true)')
    try:
        validate_settings(ModelParams.from_mapping(values), NodeSettings.from_mapping(values))
    except ValueError as exc:
        raise _error(path, str(exc)) from None
    return values, warnings
