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


"""The paper's Section 4 inputs (Cases 1-3), with the analytic velocity it gives."""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Callable

__all__ = ['Case', 'CASES']

_F = 0.2  # Hz, the input frequency of Cases 2 and 3


@dataclass(frozen=True)
class Case:
    """An input ``u_m(t)`` (m) with ``v_m(t) = d u_m/dt`` (m/s), its end time, initial values."""

    number: int
    title: str
    u_m: Callable[[float], float]
    v_m: Callable[[float], float]
    T: float  # s
    initial: dict  # overrides of u_u0, v_u0, u_l0, v_l0 (relative to u_m(0) = 0)


CASES: dict[int, Case] = {
    1: Case(
        1,
        'linearly increasing input velocity: u_m = 0.02 t^2',
        lambda t: 0.02 * t * t,
        lambda t: 0.04 * t,
        10.0,
        {'u_u0': 0.0, 'v_u0': 0.0, 'u_l0': 0.0, 'v_l0': 0.0},
    ),
    2: Case(
        2,
        'oscillating input: u_m = (1 - cos(2 pi f t))/2, f = 0.2 Hz',
        lambda t: 0.5 * (1.0 - math.cos(2.0 * math.pi * _F * t)),
        lambda t: math.pi * _F * math.sin(2.0 * math.pi * _F * t),
        6.0,
        {'u_u0': 0.0, 'v_u0': 0.0, 'u_l0': 0.0, 'v_l0': 0.0},
    ),
    3: Case(
        3,
        'small oscillating input: u_m = (1 - cos(2 pi f t))/10, f = 0.2 Hz',
        lambda t: 0.1 * (1.0 - math.cos(2.0 * math.pi * _F * t)),
        lambda t: math.pi * _F / 5.0 * math.sin(2.0 * math.pi * _F * t),
        6.0,
        {'u_u0': 0.0001, 'v_u0': 0.0, 'u_l0': -0.00011, 'v_l0': 0.0},
    ),
}
