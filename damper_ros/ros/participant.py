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
A fresh Fast DDS participant id for every start of damper_node (restart after ``kill -9``).

Why: Fast DDS gives a new participant the lowest free participant id, and the id fixes the
participant's unicast ports (RTPS port mapping: ``7400 + 250 d + 10 + 2 p`` for discovery,
``+ 11`` for user data, on UDP and on shared memory alike).  A node killed with ``-9`` says no
goodbye, so its peers keep it, and its locators, until its lease runs out (20 s by default).
A node started again at once takes the same id and so the same ports; with Fast DDS 2.14
the rig's writer then matches the new reader as quickly as ever, but samples reach it only
seconds later (seen on UDP and shared memory, reliable and best effort).  With an id that the
killed process did not have, the first sample arrives as soon as the endpoints match, as after
a clean exit.  A plain publisher does not see this: its samples go to the peers' unchanged
ports.  ``bash scripts/bench.sh --only faults`` measures both ways against a plain publisher.

What: before the participant exists (rclpy makes it with the first node), :func:`apply` picks the
next id after the
one the previous damper_node start in this domain took (kept in a small state file under a
lock), skipping ids whose ports are taken, from the upper half of the ids the domain's port
range allows (Fast DDS hands out the lower ones first), writes a Fast DDS XML profile that
sets only that id, and points ``FASTRTPS_DEFAULT_PROFILES_FILE`` at it.  It does nothing when
the RMW is not Fast DDS, when the user has a Fast DDS profile of their own (their file wins),
when ``ROS_STATIC_PEERS`` is set (Fast DDS sends a static peer's discovery to the ports of the
first few ids only), or when ``DAMPER_ROS_PARTICIPANT_ID=auto``; ``DAMPER_ROS_PARTICIPANT_ID=<n>``
pins the id.
If an id's port is taken after all (a race with another process), Fast DDS itself moves on
to the next free ports.

No rclpy here: the node's ``main`` calls it and logs what it returns.
"""

from __future__ import annotations

import fcntl
import os
import socket
import tempfile
from typing import Callable, Mapping, MutableMapping, Optional

__all__ = ['apply', 'choose', 'id_range', 'ports', 'ENV_CHOICE']

#: Environment variable: ``auto`` leaves the id to Fast DDS, an integer pins it.
ENV_CHOICE = 'DAMPER_ROS_PARTICIPANT_ID'

# RTPS well-known port mapping (DDSI-RTPS 2.x, 9.6.1.1; Fast DDS defaults), in UDP port numbers
PORT_BASE = 7400  # PB
DOMAIN_GAIN = 250  # DG
PARTICIPANT_GAIN = 2  # PG
OFFSET_META_UNICAST = 10  # d1: discovery (metatraffic) unicast
OFFSET_USER_UNICAST = 11  # d3: user data unicast
PORT_MAX = 65535
#: Fast DDS's own ceiling on automatic ids (the port mapping leaves 120 per domain).
MAX_ID = 119

# Environment variables through which a user gives Fast DDS an XML profile of their own
_USER_PROFILE_VARS = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
_USER_PROFILE_FILES = (
    'DEFAULT_FASTRTPS_PROFILES.xml',
    'DEFAULT_FASTDDS_PROFILES.xml',
)  # read from the cwd
_FASTDDS_RMWS = (
    '',
    'rmw_fastrtps_cpp',
    'rmw_fastrtps_dynamic_cpp',
)  # "" = the default RMW of Jazzy

_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<!-- written by damper_ros (damper_ros/ros/participant.py): only the participant id, else default
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="damper_ros_participant_{pid}" is_default_profile="true">
    <rtps><participantID>{pid}</participantID></rtps>
  </participant>
</profiles>
"""


def ports(domain: int, pid: int) -> tuple[int, int]:
    """Return the unicast discovery and user-data port numbers of participant ``pid``."""
    base = PORT_BASE + DOMAIN_GAIN * domain + PARTICIPANT_GAIN * pid
    return base + OFFSET_META_UNICAST, base + OFFSET_USER_UNICAST


def _top(domain: int) -> int:
    """Return the largest id whose ports exist in ``domain``."""
    return min(MAX_ID, (PORT_MAX - ports(domain, 0)[1]) // PARTICIPANT_GAIN)


def id_range(domain: int) -> range:
    """Return the ids handed out in ``domain``: the upper half of those whose ports exist."""
    top = _top(domain)
    return range(top // 2 + 1, top + 1)


def port_free(port: int) -> bool:
    """Return True if a UDP socket can bind ``port`` on all interfaces now (as Fast DDS does)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(('0.0.0.0', port))
        except OSError:
            return False
    return True


def choose(
    domain: int, previous: Optional[int], is_free: Callable[[int], bool] = port_free
) -> Optional[int]:
    """
    Return the first id after ``previous`` (cyclically in :func:`id_range`) with both ports free.

    Never ``previous`` itself unless it is the only one free; None if none is free.
    """
    ids = list(id_range(domain))
    if not ids:
        return None
    start = ids.index(previous) + 1 if previous in ids else 0
    for k in range(len(ids)):
        pid = ids[(start + k) % len(ids)]
        if all(is_free(p) for p in ports(domain, pid)):
            return pid
    return None


def _state_dir() -> str:
    path = os.path.join(tempfile.gettempdir(), f'damper_ros_{os.getuid()}')
    os.makedirs(path, mode=0o700, exist_ok=True)
    return path


def apply(
    environ: MutableMapping[str, str] = os.environ,
    cwd: Optional[str] = None,
    state_dir: Optional[str] = None,
) -> str:
    """
    Give the participant this process is about to create a fresh id; returns what was done.

    Sets ``FASTRTPS_DEFAULT_PROFILES_FILE`` in ``environ`` when it picks an id; the returned text
    (one line, for the log) says which id, or why the id was left to Fast DDS.
    """
    choice = environ.get(ENV_CHOICE, '').strip()
    why = _left_alone(environ, cwd if cwd is not None else os.getcwd(), choice)
    if why:
        return f'participant id left to Fast DDS ({why})'
    try:
        domain = int(environ.get('ROS_DOMAIN_ID', '0') or '0')
    except ValueError:
        return 'participant id left to Fast DDS (ROS_DOMAIN_ID is not an integer)'
    directory = state_dir or _state_dir()
    if choice:
        try:
            pid = int(choice)
        except ValueError:
            return (
                f"participant id left to Fast DDS ({ENV_CHOICE}={choice!r} is neither 'auto' nor"
                ' an integer)'
            )
        if not 0 <= pid <= _top(domain):
            return (
                f'participant id left to Fast DDS ({ENV_CHOICE}={pid} has no ports in domain'
                f' {domain})'
            )
        how = f'pinned by {ENV_CHOICE}'
    else:
        with open(
            os.path.join(directory, f'participant_domain_{domain}.lock'), 'a+', encoding='ascii'
        ) as fh:
            fcntl.flock(
                fh, fcntl.LOCK_EX
            )  # one start at a time per domain reads and advances the state
            fh.seek(0)
            text = fh.read().strip()
            previous = int(text) if text.isdigit() else None
            pid = choose(domain, previous)
            if pid is None:
                return (
                    f'participant id left to Fast DDS (no free id in {id_range(domain)} of domain'
                    f' {domain})'
                )
            fh.seek(0)
            fh.truncate()
            fh.write(str(pid))
        how = (
            "the next after the previous start's"
            if previous is not None
            else 'the first of the range'
        )
    path = os.path.join(directory, f'fastdds_participant_{pid}.xml')
    tmp = f'{path}.{os.getpid()}'
    with open(tmp, 'w', encoding='ascii') as fh:
        fh.write(_PROFILE.format(pid=pid))
    os.replace(tmp, path)  # atomic: a concurrent start reads a whole file
    environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = path
    return (
        f'Fast DDS participant id {pid} ({how}; a restart after a crash must not take the killed '
        f"process's ports; {ENV_CHOICE}=auto turns this off)"
    )


def _left_alone(environ: Mapping[str, str], cwd: str, choice: str) -> str:
    """Why the id is not ours to choose, or '' if it is."""
    if choice.lower() == 'auto':
        return f'{ENV_CHOICE}=auto'
    rmw = environ.get('RMW_IMPLEMENTATION', '')
    if rmw not in _FASTDDS_RMWS:
        return f'RMW_IMPLEMENTATION={rmw}'
    if environ.get('ROS_STATIC_PEERS'):
        return 'ROS_STATIC_PEERS is set: static peers look for the ids Fast DDS hands out first'
    for var in _USER_PROFILE_VARS:
        if environ.get(var):
            return f'{var} is set: your profile decides'
    for name in _USER_PROFILE_FILES:
        if os.path.exists(os.path.join(cwd, name)):
            return f'{name} in the working directory decides'
    return ''
