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
The model's backends: the compiled kernel or its Python reference, chosen per instance.

A backend is the three hot functions of the model: the stepping loop, the
main-piston coefficients and the input line's half/end values.  ``'c'`` is
``damper_ros.core._kernel`` (built from ``_kernel.c`` where a C compiler is);
``'python'`` is the reference in :mod:`damper_ros.core.model` and
:mod:`damper_ros.core.inputs`.  They give the same doubles (test/test_kernel.py).
The default is ``'c'`` where it is built, unless ``DAMPER_ROS_BACKEND=python``.
"""

from __future__ import annotations

import functools
import os
from typing import Callable, NamedTuple, Optional

from .reference import python_half_end, python_loop, python_main_coefficients

__all__ = ['Backend', 'BACKEND_NAMES', 'compiled_available', 'get_backend', 'reference_chosen']

#: The backend names :func:`get_backend` takes.
BACKEND_NAMES = ('c', 'python')


class Backend(NamedTuple):
    """The hot functions of one backend (signatures of the Python reference)."""

    name: str
    loop: Callable  # model.python_loop: a tuple in the order of model.LoopResult
    main_coefficients: Callable  # model.python_main_coefficients
    half_end: Callable  # reference.python_half_end


def _compiled_module():
    try:
        from . import _kernel  # noqa: PLC0415
    except ImportError:  # not built (no C compiler where the package was installed)
        return None
    return _kernel


def reference_chosen() -> bool:
    """Return True if ``DAMPER_ROS_BACKEND=python`` asks for the Python references throughout."""
    return os.environ.get('DAMPER_ROS_BACKEND') == 'python'


def compiled_available() -> bool:
    """Return True if the compiled kernel is built."""
    return _compiled_module() is not None


@functools.lru_cache(maxsize=None)
def _make(name: str) -> Backend:
    if name == 'python':
        return Backend('python', python_loop, python_main_coefficients, python_half_end)
    kernel = _compiled_module()
    if kernel is None:
        raise ValueError(
            "backend 'c': the compiled kernel is not built (no C compiler at install)"
        )
    return Backend('c', kernel.loop, kernel.main_coefficients, kernel.half_end)


def get_backend(name: Optional[str] = None) -> Backend:
    """Return the backend ``name`` (``'c'`` or ``'python'``; None: the default)."""
    if name is None:
        name = os.environ.get('DAMPER_ROS_BACKEND') or ('c' if compiled_available() else 'python')
    if name not in BACKEND_NAMES:
        raise ValueError(f"backend {name!r}: expected one of {', '.join(BACKEND_NAMES)}")
    return _make(name)
