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
Fixtures for launch-free node tests: a Context per test on its own DDS domain, loopback only.

Each test claims a ROS domain id that no other process on the machine holds
(benchmarks.isolation: an flock per id), so two test runs never hear each other;
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST keeps traffic on loopback.
"""

import os
import sys

from hypothesis import settings
import pytest

# the repository root, for the benchmarks package (not installed), *after* the installed
# damper_ros: under colcon test the package under test is the installed one, kernel and all
sys.path.append(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

# Property tests: the same examples on every run by default (a suite that gates a merge
# should not change its verdict by chance); HYPOTHESIS_PROFILE=explore draws new ones on
# every run.  A counterexample found while exploring becomes a fixed test.
settings.register_profile('repeatable', derandomize=True)
settings.register_profile('explore', derandomize=False)
settings.load_profile(os.environ.get('HYPOTHESIS_PROFILE', 'repeatable'))


@pytest.fixture
def domain_id():
    """Claim a ROS domain id for this test alone; also exported for subprocesses."""
    from benchmarks.isolation import claim_domain, release_domain  # noqa: PLC0415

    domain, lock = claim_domain()
    old = os.environ.get('ROS_DOMAIN_ID')
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    try:
        yield domain
    finally:
        if old is None:
            os.environ.pop('ROS_DOMAIN_ID', None)
        else:
            os.environ['ROS_DOMAIN_ID'] = old
        release_domain(lock)


@pytest.fixture
def context(domain_id):
    """Initialise an rclpy Context on the test's own domain; shut it down afterwards."""
    import rclpy  # noqa: PLC0415 - the model tests need no rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    try:
        yield ctx
    finally:
        ctx.try_shutdown()
