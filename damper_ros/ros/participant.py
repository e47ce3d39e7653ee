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

What: before the participant exists (rclpy makes it with the first node), :func:`apply` picks
the lowest id of the first :data:`DISCOVERABLE` ids that is free and is not the one the
previous damper_node start in this domain took (kept in a state file), writes a Fast DDS XML
profile that sets only that id, and points ``FASTRTPS_DEFAULT_PROFILES_FILE`` at it.  These
first ids are the ones whose ports a participant's discovery announces to first (Fast DDS's
initial peers range), so a tool started after the node finds it as soon as it would find
any node.  The state lives in a private directory (``$XDG_RUNTIME_DIR/damper_ros``, else
``$ROS_HOME/damper_ros`` or ``~/.ros/damper_ros``) that must be a directory of this user's
with mode 0700 (not a link); its files are opened without following links, the profile is
written to a fresh file and moved into place, and the lock is waited for at most
:data:`LOCK_WAIT_S`.  Any failure leaves the id to Fast DDS, with the reason in the one log
line.  It does nothing when the RMW is not Fast DDS, when the user has a Fast DDS profile of
their own (their file wins), when ``ROS_STATIC_PEERS`` is set, or when
``DAMPER_ROS_PARTICIPANT_ID=auto``; ``DAMPER_ROS_PARTICIPANT_ID=<n>`` pins the id.  If an
id's port is taken after all (a race with another process), Fast DDS itself moves on to
the next free ports.

No rclpy here: the node's ``main`` calls it and logs what it returns.
"""

from __future__ import annotations

import errno
import fcntl
import os
import socket
import stat
import time
from typing import Callable, Mapping, MutableMapping, Optional

__all__ = ['apply', 'choose', 'id_range', 'ports', 'private_dir', 'ENV_CHOICE']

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
#: The ids chosen from: Fast DDS's default initial peers range (``s_maximumInitialPeersRange``),
#: the ids whose discovery ports a new participant announces itself to first.
DISCOVERABLE = 4
#: The longest wait for the state file's lock, s; then the id is left to Fast DDS.
LOCK_WAIT_S = 1.0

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
    """Return the ids chosen from in ``domain``: the first :data:`DISCOVERABLE` with ports."""
    return range(0, min(DISCOVERABLE, _top(domain) + 1))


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
    Return the lowest id of :func:`id_range` with both ports free that is not ``previous``.

    ``previous`` itself only if it is the only one free; None if none is free.
    """
    free = [pid for pid in id_range(domain) if all(is_free(p) for p in ports(domain, pid))]
    others = [pid for pid in free if pid != previous]
    return (others or free or [None])[0]


class _Refused(Exception):
    """The state cannot be used safely; the message says why (for the one log line)."""


def private_dir(environ: Mapping[str, str] = os.environ) -> str:
    """
    Return the state directory, created 0700; raise _Refused unless it is private.

    ``$XDG_RUNTIME_DIR/damper_ros`` (a per-user tmpfs), else ``$ROS_HOME/damper_ros``, else
    ``~/.ros/damper_ros``.  It must be a directory (not a link) owned by this user, with no
    access for group or others: whoever could write it would choose the profile the node loads.
    """
    base = environ.get('XDG_RUNTIME_DIR') or environ.get('ROS_HOME') or os.path.join(
        os.path.expanduser('~'), '.ros')
    path = os.path.join(base, 'damper_ros')
    try:
        os.makedirs(path, mode=0o700, exist_ok=True)
        st = os.lstat(path)
    except OSError as exc:
        raise _Refused(f'state directory {path}: {exc.strerror}') from None
    if not stat.S_ISDIR(st.st_mode):
        raise _Refused(f'state directory {path} is not a directory (a link?)')
    if st.st_uid != os.getuid() or st.st_mode & 0o077:
        raise _Refused(f'state directory {path} is not private (owner {st.st_uid}, mode '
                       f'{stat.S_IMODE(st.st_mode):o}; needs this user and 0700)')
    return path


def _open_private(path: str, flags: int) -> int:
    """Open a file in the private directory without following a link; check it is ours."""
    fd = os.open(path, flags | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode) or st.st_uid != os.getuid():
        os.close(fd)
        raise _Refused(f'{path} is not a regular file of this user')
    return fd


def _lock(fd: int, wait_s: float) -> bool:
    """Take an exclusive lock on ``fd`` within ``wait_s``; return False if it stays held."""
    deadline = time.monotonic() + wait_s
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except OSError as exc:
            if exc.errno not in (errno.EAGAIN, errno.EACCES) or time.monotonic() > deadline:
                return False
        time.sleep(0.01)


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
    try:
        directory = state_dir or private_dir(environ)
        if choice:
            try:
                pid = int(choice)
            except ValueError:
                return (
                    f"participant id left to Fast DDS ({ENV_CHOICE}={choice!r} is neither 'auto'"
                    ' nor an integer)'
                )
            if not 0 <= pid <= _top(domain):
                return (
                    f'participant id left to Fast DDS ({ENV_CHOICE}={pid} has no ports in domain'
                    f' {domain})'
                )
            how = f'pinned by {ENV_CHOICE}'
        else:
            pid, previous = _next_id(directory, domain)
            if pid is None:
                return (
                    f'participant id left to Fast DDS (no free id in {id_range(domain)} of domain'
                    f' {domain})'
                )
            how = (
                "the lowest free one but the previous start's" if previous is not None
                else 'the lowest free one'
            )
        path = os.path.join(directory, f'fastdds_participant_{pid}.xml')
        tmp = f'{path}.{os.getpid()}'
        fd = _open_private(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL)
        with os.fdopen(fd, 'w', encoding='ascii') as fh:
            fh.write(_PROFILE.format(pid=pid))
        os.replace(tmp, path)  # atomic: a concurrent start reads a whole file
    except _Refused as exc:
        return f'participant id left to Fast DDS ({exc})'
    except OSError as exc:
        return f'participant id left to Fast DDS ({exc.filename or directory}: {exc.strerror})'
    environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = path
    return (
        f'Fast DDS participant id {pid} ({how}; a restart after a crash must not take the killed '
        f"process's ports; {ENV_CHOICE}=auto turns this off)"
    )


def _next_id(directory: str, domain: int) -> tuple[Optional[int], Optional[int]]:
    """Choose the id under the state file's lock and record it; return (id, previous)."""
    fd = _open_private(os.path.join(directory, f'participant_domain_{domain}.lock'),
                       os.O_RDWR | os.O_CREAT)
    with os.fdopen(fd, 'r+', encoding='ascii') as fh:
        if not _lock(fh.fileno(), LOCK_WAIT_S):
            raise _Refused(f'the state of domain {domain} stays locked by another process')
        text = fh.read(16).strip()
        previous = int(text) if text.isdigit() else None
        pid = choose(domain, previous)
        if pid is not None:
            fh.seek(0)
            fh.truncate()
            fh.write(str(pid))
    return pid, previous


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
