"""Fixtures for launch-free node tests: a Context per test on its own DDS domain, loopback only.

Each test claims a ROS domain id that no other process on this machine holds (an
flock on /tmp/damper_ros_domain_<id>.lock), so two test runs never hear each
other; ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST keeps traffic on loopback.
"""

import fcntl
import os
import random
import time

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

_DOMAINS = range(1, 233)  # valid Fast DDS domain ids (0 is the default: avoided)


def _claim_domain():
    ids = list(_DOMAINS)
    random.Random(os.getpid() ^ time.monotonic_ns()).shuffle(ids)
    for domain in ids:
        fh = open(f"/tmp/damper_ros_domain_{domain}.lock", "w")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            continue
        return domain, fh
    raise RuntimeError("no free ROS domain id on this machine")


@pytest.fixture
def domain_id():
    """A ROS domain id held by this test alone; also exported for subprocesses."""
    domain, lock = _claim_domain()
    old = os.environ.get("ROS_DOMAIN_ID")
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    try:
        yield domain
    finally:
        if old is None:
            os.environ.pop("ROS_DOMAIN_ID", None)
        else:
            os.environ["ROS_DOMAIN_ID"] = old
        fcntl.flock(lock, fcntl.LOCK_UN)
        lock.close()


@pytest.fixture
def context(domain_id):
    """An initialised rclpy Context on the test's own domain, shut down afterwards."""
    import rclpy  # noqa: PLC0415 - the model tests need no rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    try:
        yield ctx
    finally:
        ctx.try_shutdown()
