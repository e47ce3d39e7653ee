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
The entry point of ``damper_node``: stop requests, usage, ``main``; no ROS import at load.

rclpy's own handler chains to Python's default SIGINT handler, which raises
KeyboardInterrupt inside whatever runs (an import, a callback: the EventsExecutor then logs
it with a stack trace), and SIGTERM's default kills the process (status -15).  The console
scripts install :class:`StopRequest` before they import rclpy, so a signal at any time, the
first fraction of a second of start-up included, ends the command with status 0 and no
traceback.  (The interpreter's own start-up, before the first line of the script, is not
the script's to guard: with ``DAMPER_ROS_ANNOUNCE_HANDLERS=1`` ``damper_node`` writes
:data:`HANDLERS_LINE` to stderr once its handlers are in, for a test or a supervisor that
must know when a signal is the node's to honour.)  rclpy and the node are imported inside
:func:`main`, after the handlers: the node, the rig, ``damper_watch`` and the benchmark peers
use :class:`StopRequest` and :func:`finish` from here, and nothing here imports them at load.
"""

from __future__ import annotations

import os
import signal
import sys
from typing import Any, Optional

from ..core.params import default_parameter_file, SPECS

__all__ = ['finish', 'HANDLERS_LINE', 'main', 'managed_main', 'node_main', 'StopRequest',
           'usage']

#: The line ``damper_node`` writes with ``DAMPER_ROS_ANNOUNCE_HANDLERS=1`` once its handlers
#: are installed.
HANDLERS_LINE = 'damper_node: stop handlers installed'


class StopRequest:
    """SIGINT/SIGTERM handler that only records the request; :attr:`requested` says it came."""

    def __init__(self) -> None:
        self.requested = False
        self._old = {
            sig: signal.signal(sig, self._handle) for sig in (signal.SIGINT, signal.SIGTERM)
        }

    def _handle(self, signum: int, frame: Any) -> None:
        self.requested = True

    def restore(self) -> None:
        """Put the handlers back as they were."""
        for sig, handler in self._old.items():
            signal.signal(sig, handler)


def finish(node: Any, stop: StopRequest) -> None:
    """
    End a command's ROS part: destroy ``node`` (if made), shut rclpy down, restore handlers.

    The one shutdown tail of every command that spins a node (damper_node, damper_rig,
    damper_watch, the benchmark peers).
    """
    import rclpy  # noqa: PLC0415 - the command has imported it already

    if node is not None:
        node.destroy_node()
    rclpy.try_shutdown()
    stop.restore()


def usage(managed: bool = False) -> str:
    """Return the command's usage: ROS arguments, the parameter file, the parameters, the docs."""
    settings = ', '.join(spec.name for spec in SPECS.values() if spec.group == 'node')
    name = 'damper_managed_node' if managed else 'damper_node'
    lifecycle = (
        'A managed (lifecycle) node: it starts unconfigured and follows its transitions:\n'
        'ros2 lifecycle set /damper_node configure (reads and checks the parameters, builds\n'
        'the model), activate (subscribes and publishes), deactivate (stops, keeps the model),\n'
        'cleanup, shutdown.\n\n') if managed else ''
    return (
        f'usage: {name} [-h] [--ros-args [--params-file FILE] [-p NAME:=VALUE] '
        '[-r FROM:=TO] ...]\n\n'
        f'Every ROS argument goes after --ros-args: {name} --ros-args --params-file '
        'my.yaml\n\n' + lifecycle +
        'The sub-piston oil damper (Watanabe & Yoshikawa 2024) as a live force source: it '
        "subscribes 'displacement'\n(std_msgs/Float64, m; input_type:=joint_state: "
        "'joint_states', sensor_msgs/JointState) and publishes 'force'\n(N), 'energy/upper', "
        "'energy/lower' (J), optionally a WrenchStamped (wrench_topic) and an effort\ncommand "
        "(effort_topic), and /diagnostics; service '~/reset'.  Samples are timed by "
        'input_stamp\n(auto: the sample clock of a Float64 publisher, header.stamp of a '
        'JointState).\n\n'
        'A whole vehicle: -p joint_names:=[fl,fr,rl,rr] steps a damper per JointState entry, each '
        'with its own\nparameters (fl.K_u), topics (fl/force, ...), status and service '
        "'~/fl/reset'; effort_topic carries all N.\n\n"
        '  --params-file FILE  a ROS 2 parameter file, keyed by the node name or /**\n'
        f'                      (every default: {default_parameter_file()})\n'
        '  -p NAME:=VALUE      one parameter; a double needs a decimal point (25240.0)\n'
        '  -r __ns:=/rig/fl    a namespace; -r displacement:=/my/topic remaps a topic\n\n'
        f'node settings: {settings}\n'
        'model parameters: Table 1 of the paper, the initial values and dt.  Units, defaults and\n'
        'ranges: docs/PARAMETERS.md, or `ros2 param describe /damper_node NAME`.\n'
    )


def main(args: Optional[list[str]] = None, stop: Optional[StopRequest] = None,
         managed: bool = False) -> int:
    """
    ``damper_node [--ros-args ...]``: run until Ctrl-C or SIGTERM (exit 0); ``-h``: usage.

    Exit 1 with one line on a parameter file that cannot be used or parameters out of range.
    ``stop``: the stop request the console script installed before its imports.
    ``managed``: ``damper_managed_node``, which waits for its lifecycle transitions (a
    parameter problem then fails ``configure``, and the process runs on).
    """
    argv = sys.argv if args is None else list(args)
    own = argv[1:argv.index('--ros-args')] if '--ros-args' in argv else argv[1:]
    if '-h' in own or '--help' in own:
        try:
            print(usage(managed), flush=True)
        except BrokenPipeError:  # `damper_node -h | head`: the reader closed the pipe
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    stop = stop or StopRequest()  # first: a signal during start-up is honoured too
    # after the handlers: rclpy's import takes a while
    import rclpy  # noqa: PLC0415
    from rclpy.executors import ExternalShutdownException  # noqa: PLC0415
    from rclpy.signals import SignalHandlerOptions  # noqa: PLC0415

    from . import participant  # noqa: PLC0415
    from ._rclpy_compat import RCLError  # noqa: PLC0415
    from .managed import DamperManagedNode  # noqa: PLC0415
    from .node import DamperNode  # noqa: PLC0415
    from .parameters import (  # noqa: PLC0415
        argument_error, check_parameter_files, check_strict, first_line, loaded_text,
        override_warnings, ParameterStartupError,
    )
    from .spin import spin  # noqa: PLC0415
    from ..core.paramfile import section_warnings  # noqa: PLC0415

    refused = argument_error(own)
    if refused:
        print(f'damper_node: error: {refused}', file=sys.stderr)
        stop.restore()
        return 2
    node = None
    status = 0
    try:
        # one line for what rcl would refuse at length
        files = check_parameter_files(argv)
        if stop.requested:
            return 0
        participant_note = participant.apply()  # before the DDS participant exists
        try:
            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        except RCLError as exc:  # the arguments rcl refuses (ours have been checked)
            raise ParameterStartupError(first_line(exc)) from None
        node = DamperManagedNode() if managed else DamperNode()
        node.get_logger().info(participant_note)
        node.get_logger().info(loaded_text(files, argv))
        fqn = node.get_fully_qualified_name()
        # the names that are no parameter of the node (the joints' <joint>.<name> are)
        node.unknown_of = lambda joints: (section_warnings(files, fqn, joints)
                                          + override_warnings(argv, joints))
        if not managed:  # the managed node checks them in its configure transition
            unknown = node.unknown_of(node.parameters.joints)
            check_strict(unknown, node.stepper.settings.strict_parameters)
            for note in unknown:
                node.get_logger().warning(note)
        if not stop.requested:
            spin(node, stop, node.executor_name)
    except ParameterStartupError as exc:
        print(f'damper_node: error: invalid parameters: {exc}', file=sys.stderr)
        status = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        finish(node, stop)
    return status


def node_main() -> int:
    """``damper_node``: record stop requests first, then import the node and run it."""
    stop = StopRequest()
    if os.environ.get('DAMPER_ROS_ANNOUNCE_HANDLERS') == '1':
        print(HANDLERS_LINE, file=sys.stderr, flush=True)
    return main(stop=stop)


def managed_main() -> int:
    """``damper_managed_node``: the lifecycle node, brought up by ``ros2 lifecycle set``."""
    stop = StopRequest()
    return main(stop=stop, managed=True)


if __name__ == '__main__':
    sys.exit(node_main())
