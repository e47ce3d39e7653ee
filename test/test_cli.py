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
Every command as a user types it: the README's own lines, each tool's ``--help``, mistakes.

The README's lines run exactly as printed (defaults, progress bars on, default outputs) in
a scratch folder that holds the inputs they name, under umask 022; the long-running ones
(``damper_node``, ``damper_rig``, ``damper_watch``) run together, as in three terminals,
and stop on Ctrl-C.
"""

import argparse
import importlib
import math
import os
import re
import shlex
import shutil
import signal
import subprocess
import time

from damper_ros.core.paramfile import load_parameter_file
from processes import console_scripts, stderr_until, tool_command
import pytest
from test_bags import build_bag

pytestmark = pytest.mark.slow

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
README = os.path.join(ROOT, 'README.md')
#: Console scripts that run until Ctrl-C: the README's lines of them run side by side.
LONG_RUNNING = ('damper_node', 'damper_managed_node', 'damper_rig', 'damper_watch')
#: A scratch folder's inputs for the README's lines: the design the peak curve is made of.
TRUE_C_D, TRUE_K_U = 0.6, 30000.0


def readme_commands():
    """Return the README's command lines (bash blocks) that start one of the console scripts."""
    scripts = console_scripts()
    lines, block = [], False
    with open(README, encoding='utf-8') as fh:
        for raw in fh:
            if raw.startswith('```'):
                block = (not block) and raw.strip() == '```bash'
                continue
            words = shlex.split(raw, comments=True) if block else []
            if words and words[0] in scripts:
                lines.append(words)
    return lines


def _umask_022():
    os.umask(0o022)


def _run(words, cwd, timeout=600):
    return subprocess.run(tool_command(words[0]) + words[1:], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout, preexec_fn=_umask_022)


def _inputs(folder):
    """Write the files the README's lines name: rig.csv, my.yaml, run.mcap, measured.csv."""
    with open(folder / 'rig.csv', 'w', encoding='utf-8') as fh:
        fh.write('t,u_m\n')
        fh.writelines(f'{k * 1e-3!r},{0.02 * math.sin(2 * math.pi * 2.0 * k * 1e-3)!r}\n'
                      for k in range(2001))
    os.makedirs(folder / 'config', exist_ok=True)
    shutil.copy(os.path.join(ROOT, 'config', 'damper.yaml'), folder / 'config' / 'damper.yaml')
    shutil.copy(os.path.join(ROOT, 'config', 'damper.yaml'), folder / 'my.yaml')
    shutil.copy(os.path.join(ROOT, 'config', 'damper.yaml'), folder / 'my_damper.yaml')
    bag = folder / 'run_bag'
    build_bag(bag, 'mcap')
    (mcap,) = [p for p in bag.iterdir() if p.suffix == '.mcap']
    shutil.move(str(mcap), folder / 'run.mcap')
    truth = _run(['damper_dyno', '--no-progress', '--set', f'C_d={TRUE_C_D!r}', '--set',
                  f'K_u={TRUE_K_U!r}', '--out', 'truth'], folder)
    assert truth.returncode == 0, truth.stderr
    shutil.copy(folder / 'truth' / 'dyno_points.csv', folder / 'measured.csv')


def _outputs(words):
    """Return the files and folders a command line names after an output option."""
    opts = ('--out', '--plot', '--out-params', '--out-bag')
    return [words[i + 1] for i, w in enumerate(words[:-1]) if w in opts]


def _check_modes(path):
    """Every file written is readable by others under umask 022 (0644)."""
    paths = [os.path.join(d, f) for d, _, fs in os.walk(path) for f in fs] \
        if os.path.isdir(path) else [path]
    assert paths, path
    for p in paths:
        assert os.stat(p).st_mode & 0o777 == 0o644, (p, oct(os.stat(p).st_mode))


@pytest.mark.long
def test_the_readme_lines_run_as_printed(tmp_path, domain_id):
    lines = readme_commands()
    assert {w[0] for w in lines} >= set(console_scripts()) - {'damper_demo'}, lines
    _inputs(tmp_path)
    for words in lines:
        if words[0] in LONG_RUNNING or words[0] == 'damper_demo':
            continue
        r = _run(words, tmp_path)
        assert r.returncode == 0, (words, r.stderr[-2000:])
        assert 'Traceback' not in r.stderr, (words, r.stderr)
        if '--help' not in words and words[0] != 'damper_sim':
            # the progress bars are on by default (tqdm: 'NNN/NNN' or 'NN batch')
            assert re.search(r'\d+(/\d+|batch)', r.stderr), (words, r.stderr[-500:])
        for out in _outputs(words):
            _check_modes(str(tmp_path / out))
        if '--out-params' in words:
            fitted = tmp_path / words[words.index('--out-params') + 1]
            header = fitted.read_text(encoding='utf-8').splitlines()[0]
            assert re.fullmatch(r'# written by damper_fit: (\w+ = [-+0-9.e]+(, )?)+', header), \
                header
            values, warnings = load_parameter_file(str(fitted))
            assert warnings == []
            assert values['C_d'] == pytest.approx(TRUE_C_D, rel=1e-3), values['C_d']
            assert values['K_u'] == pytest.approx(TRUE_K_U, rel=1e-3), values['K_u']


def test_the_readme_node_rig_and_watch_lines_run_together(tmp_path, domain_id):
    """damper_node, damper_rig and damper_watch as the README prints them, then Ctrl-C."""
    lines = [w for w in readme_commands() if w[0] in LONG_RUNNING and '--help' not in w]
    node = next(w for w in lines if w[0] == 'damper_node')
    rig = next(w for w in lines if w[0] == 'damper_rig')
    watch = next(w for w in lines if w[0] == 'damper_watch')
    _inputs_node_only(tmp_path)
    procs = []
    try:
        for words in (node, watch, rig):
            procs.append(subprocess.Popen(tool_command(words[0]) + words[1:], cwd=tmp_path,
                                          stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                          text=True))
        # the watch's status lines show the node's force stream once the rig publishes
        streaming, seen = False, []
        deadline = time.monotonic() + 60.0
        while not streaming:
            assert time.monotonic() < deadline, ('no force stream in the watch', seen[-5:])
            line = procs[1].stdout.readline()
            assert line, ('damper_watch exited', procs[1].poll(), procs[1].stderr.read())
            seen.append(line)
            rate = re.search(r'force (\d+)/s', line)
            streaming = rate is not None and float(rate.group(1)) > 100.0
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        results = [(p.args[0], *p.communicate(timeout=60), p.returncode) for p in procs]
    for name, _, err, code in results:
        assert code == 0 and 'Traceback' not in err, (name, code, err[-2000:])


def _inputs_node_only(folder):
    os.makedirs(folder / 'config', exist_ok=True)
    for name in ('damper.yaml', 'vehicle.yaml'):
        shutil.copy(os.path.join(ROOT, 'config', name), folder / 'config' / name)


@pytest.mark.long
def test_the_readme_vehicle_lines_run_together(tmp_path, context):
    """The README's vehicle node and 4-joint rig: every joint's force streams, then Ctrl-C."""
    from rclpy.executors import SingleThreadedExecutor  # noqa: PLC0415
    from std_msgs.msg import Float64  # noqa: PLC0415

    lines = readme_commands()
    node = next(w for w in lines if w[0] == 'damper_node' and 'config/vehicle.yaml' in w)
    rig = next(w for w in lines if w[0] == 'damper_rig' and '--joint' in w)
    joints = rig[rig.index('--joint') + 1].split(',')
    _inputs_node_only(tmp_path)
    listener = rclpy_node(context, 'readme_vehicle_listener')
    counts = {j: 0 for j in joints}
    for j in joints:
        listener.create_subscription(
            Float64, f'{j}/force', lambda m, j=j: counts.__setitem__(j, counts[j] + 1), 100)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(listener)
    procs = []
    try:
        for words in (node, rig):
            procs.append(subprocess.Popen(tool_command(words[0]) + words[1:], cwd=tmp_path,
                                          stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                          text=True))
        deadline = time.monotonic() + 60.0
        while min(counts.values()) < 500:
            assert time.monotonic() < deadline, ('no force stream of every joint', counts)
            assert procs[0].poll() is None, procs[0].communicate()[1][-2000:]
            executor.spin_once(timeout_sec=0.01)
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        results = [(p.args[0], *p.communicate(timeout=60), p.returncode) for p in procs]
        executor.shutdown()
        listener.destroy_node()
    for name, _, err, code in results:
        assert code == 0 and 'Traceback' not in err, (name, code, err[-2000:])
    node_err = results[0][2]
    assert 'unknown parameter' not in node_err, node_err[-2000:]


def rclpy_node(context, name):
    """Return a plain rclpy node in ``context`` (the test's listener)."""
    from rclpy.node import Node  # noqa: PLC0415

    return Node(name, context=context)


@pytest.mark.parametrize('name', sorted(console_scripts()))
def test_help_opens_with_a_sentence(name):
    r = subprocess.run(tool_command(name) + ['--help'], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0 and not r.stderr.strip(), r.stderr
    text = r.stdout
    assert text.startswith(f'usage: {name}'), text[:200]
    paragraphs = [p.strip() for p in text.split('\n\n') if p.strip()]
    first = ' '.join(paragraphs[1].split())  # the paragraph after the usage
    assert re.fullmatch(r'[A-Z][^\n]*\.', first.split('. ')[0] + '.'), first
    assert '``' not in first, first


def _parsers():
    out = {}
    for name, target in console_scripts().items():
        module = importlib.import_module(target.split(':')[0])
        if hasattr(module, 'build_parser'):
            out[name] = module.build_parser()
    return out


def test_every_option_says_what_it_is_and_its_default():
    parsers = _parsers()
    assert set(parsers) == set(console_scripts()) - {'damper_node', 'damper_managed_node'}, \
        sorted(parsers)
    for name, ap in parsers.items():
        for action in ap._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            flag = action.option_strings[0] if action.option_strings else action.dest
            assert action.help, f'{name} {flag}: no help'
            chosen = any(g.required and action in g._group_actions
                         for g in ap._mutually_exclusive_groups)
            if action.nargs == 0 or action.required or chosen:  # a switch, or a must-give
                continue
            assert 'default' in action.help, f'{name} {flag}: no default in {action.help!r}'


def test_the_node_refuses_arguments_before_ros_args(tmp_path):
    """`damper_node --params-file my.yaml` would run on the defaults: exit 2, one line."""
    shutil.copy(os.path.join(ROOT, 'config', 'damper.yaml'), tmp_path / 'my.yaml')
    for words, hint in ((['--params-file', 'my.yaml'], '--ros-args --params-file'),
                        (['--foo'], '--ros-args')):
        r = _run(['damper_node', *words], tmp_path, timeout=60)
        lines = [x for x in r.stderr.splitlines() if x.strip()]
        assert r.returncode == 2 and len(lines) == 1 and hint in lines[0], (words, r.stderr)


def test_an_override_that_names_no_parameter_is_a_warning_or_fatal_when_strict(domain_id):
    """`-p rh0:=835.0` ran silently on the defaults: a WARN with the closest name."""
    proc = subprocess.Popen(tool_command('damper_node') + ['--ros-args', '-p', 'rh0:=835.0'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lines = stderr_until(proc, 'unknown parameter', 60.0)
        assert any('WARN' in x and "-p rh0: unknown parameter (ignored); did you mean 'rho'?"
                   in x for x in lines), lines
        assert any('parameters: the defaults (no --params-file); -p rh0' in x for x in lines), \
            lines
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    r = subprocess.run(tool_command('damper_node') + ['--ros-args', '-p', 'rh0:=835.0', '-p',
                                                      'strict_parameters:=true'],
                       capture_output=True, text=True, timeout=60)
    errors = [x for x in r.stderr.splitlines() if 'error' in x]
    assert r.returncode == 1 and len(errors) == 1, r.stderr
    assert "-p rh0: unknown parameter; did you mean 'rho'? (strict_parameters is true)" in \
        errors[0], errors
