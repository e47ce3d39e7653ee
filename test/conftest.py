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
(damper_ros.testing: an flock per id), so two test runs never hear each other;
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST keeps traffic on loopback.
"""

import importlib.machinery
import os
import shutil
import sys

from hypothesis import settings
import pytest

ROOT = os.path.realpath(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _prefer_the_installed_package():
    """
    Test the installed damper_ros where there is one (colcon test), not the source tree.

    ``colcon test`` runs ``python -m pytest`` in the source tree, which puts the source tree
    first on ``sys.path``; the package built and installed by ``colcon build`` (with its
    compiled kernels) is then shadowed by the sources (without them).  If damper_ros is
    found on the path outside the source tree, the source tree's entries go, and
    ``PYTHONSAFEPATH`` keeps the processes the tests start (``python -m ...``) off it too.
    In a venv with the editable install the package *is* the source tree: nothing changes.
    """
    if 'damper_ros' in sys.modules:
        return
    elsewhere = [p for p in sys.path if os.path.realpath(p or os.curdir) != ROOT]
    if importlib.machinery.PathFinder.find_spec('damper_ros', elsewhere) is not None:
        sys.path[:] = elsewhere
        os.environ['PYTHONSAFEPATH'] = '1'


_prefer_the_installed_package()
# the repository root, for the benchmarks package (not installed), *after* the installed
# damper_ros
sys.path.append(ROOT)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
# Where a C compiler is, the compiled kernels must have been built (scripts/venv.sh and
# colcon build compile them): their tests then fail rather than skip.  Without one the
# package runs its Python loops.
if shutil.which('cc') or shutil.which('gcc'):
    os.environ.setdefault('DAMPER_ROS_REQUIRE_KERNEL', '1')


def pytest_addoption(parser):
    """``--long``: run the tests marked ``long`` too (scripts/test.sh, the README's command)."""
    parser.addoption('--long', action='store_true',
                     help='run the long end-to-end tests too (marked long; scripts/test.sh does)')


def pytest_collection_modifyitems(config, items):
    """
    Skip the tests marked ``long`` without ``--long``: the inner loop and ``colcon test``.

    They are the end-to-end runs of many seconds each (the README's lines, the replay memory,
    the fault scenarios of several processes, the Dask sweeps); ``bash scripts/test.sh``
    runs them, and ``colcon test --pytest-args --long`` does under colcon.  Each skip is
    reported with this reason.
    """
    if config.getoption('--long'):
        return
    skip = pytest.mark.skip(reason='long: run with pytest --long (scripts/test.sh does)')
    for item in items:
        if 'long' in item.keywords:
            item.add_marker(skip)


def pytest_report_header(config):
    """Name the damper_ros under test and its backend (the first lines of every run)."""
    import damper_ros  # noqa: PLC0415
    from damper_ros.core.backend import compiled_available  # noqa: PLC0415

    where = os.path.dirname(os.path.abspath(damper_ros.__file__))
    kernel = 'compiled' if compiled_available() else 'Python loops (no compiled kernel)'
    return f'damper_ros under test: {where} ({kernel})'


# Property tests: the same examples on every run by default (a suite that gates a merge
# should not change its verdict by chance); HYPOTHESIS_PROFILE=explore draws new ones on
# every run.  A counterexample found while exploring becomes a fixed test.
settings.register_profile('repeatable', derandomize=True)
settings.register_profile('explore', derandomize=False)
settings.load_profile(os.environ.get('HYPOTHESIS_PROFILE', 'repeatable'))


@pytest.fixture
def domain_id():
    """Claim a ROS domain id for this test alone; also exported for subprocesses."""
    from damper_ros.testing import claim_domain, release_domain  # noqa: PLC0415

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
