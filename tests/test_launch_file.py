"""The ROS 2 launch file (`ros2 launch mtd_bringup mtd.launch.py`) starts what `mtd launch` starts.

The registries have no `launch` package, so `ros2 launch` itself cannot run
here. What is tested: the file parses and is installed where `ros2 launch`
looks for it, and the process list it builds from its launch arguments is
the command lines a real `mtd launch` with the same flags gives its children,
read from the running processes.
"""

import ast
import importlib.util
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from mtd_bringup.errors import UsageError
from mtd_bringup.processes import resolve_executable, ros_args, source_workspace

LAUNCH_FILE = Path(__file__).resolve().parents[1] / 'src' / 'mtd_bringup' / 'launch' / 'mtd.launch.py'
#: Parameters that name a file of the launcher's own temporary folder: the same kind of file, not the same path.
OWN_FILES = ('run_key_file', 'summary_path')


def load_launch_file():
    spec = importlib.util.spec_from_file_location('mtd_launch_file', LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_launch_file_parses_and_is_installed_where_ros2_launch_looks(monkeypatch):
    tree = ast.parse(LAUNCH_FILE.read_text())
    functions = {node.name for node in tree.body if isinstance(node, ast.FunctionDef)}
    assert {'generate_launch_description', 'processes'} <= functions
    calls = {node.func.attr for node in ast.walk(tree) if isinstance(node, ast.Call)
             and isinstance(node.func, ast.Attribute)}
    assert {'run_processes', 'checked_choices'} <= calls          # mtd launch's own functions, not a copy
    monkeypatch.setenv('AMENT_PREFIX_PATH', source_workspace()['AMENT_PREFIX_PATH'])
    from ament_index_python.packages import get_package_share_directory
    installed = Path(get_package_share_directory('mtd_bringup')) / 'launch' / 'mtd.launch.py'
    assert installed.read_text() == LAUNCH_FILE.read_text()


def children_command_lines(launcher, count, within=60.0):
    """{node name or process name: the command line from the executable on} of the launcher's first `count` children."""
    deadline = time.monotonic() + within
    while time.monotonic() < deadline:
        found = {}
        for child in psutil.Process(launcher.pid).children():
            try:
                line = child.cmdline()
            except psutil.Error:
                continue
            start = next((i for i, part in enumerate(line) if '/lib/mtd_' in part), None)
            if start is not None and '--ros-args' in line:
                found[child.pid] = line[start:]
        if len(found) == count:
            return sorted(found.values())
        assert launcher.poll() is None, launcher.communicate()
        time.sleep(0.05)
    raise AssertionError(f'mtd launch started {len(found)} of {count} processes within {within} s')


def without_own_files(line):
    return [part.split(':=')[0] + ':=<file>' if part.split(':=')[0] in OWN_FILES else part for part in line]


@pytest.mark.parametrize('arguments, flags', [
    ({'algorithm': 'sj', 'case': 'unknown'}, ['--algorithm', 'sj', '--case', 'unknown']),
    ({'algorithm': 'parker', 'seed': '4', 'agents_per_process': '2', 'no_bag': 'true', 'agent_timeout': '3.5'},
     ['--algorithm', 'parker', '--seed', '4', '--agents-per-process', '2', '--no-bag', '--agent-timeout', '3.5']),
])
def test_the_launch_file_starts_the_processes_mtd_launch_starts(arguments, flags, tmp_path):
    module = load_launch_file()
    common = {'steps': '30', 'warmup': '100'}
    bag = tmp_path / 'run.mcap'
    if 'no_bag' not in arguments:
        arguments = {**arguments, 'bag': str(bag)}
        flags = [*flags, '--bag', str(bag)]
    plan = module.processes({**common, **arguments}, tmp_path)
    expected = sorted(without_own_files([str(resolve_executable(package, exe)), *ros_args(node_name, params)])
                      for _, package, exe, node_name, params in plan)
    launcher = subprocess.Popen([sys.executable, '-m', 'mtd_bringup.cli', 'launch', '--steps', '30', '--warmup', '100',
                                 *flags], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        started = children_command_lines(launcher, len(plan))
        out, err = launcher.communicate(timeout=120)
    finally:
        launcher.kill()
    assert launcher.returncode == 0, err
    assert [without_own_files(line) for line in started] == expected
    assert len(plan) == (2 + 5 if 'agents_per_process' not in arguments else 2 + 3)


@pytest.mark.parametrize('arguments, says', [
    ({'seed': 'x'}, 'not what mtd launch takes'),
    ({'no_bag': 'maybe'}, 'no_bag:=maybe: true or false'),
    ({'run': '-1'}, 'run:=-1: a non-negative whole number'),
    ({'algorithm': 'nope'}, 'not what mtd launch takes'),
    ({'nodes': 'world'}, 'give every part the same --run-key-file'),
    ({'foxglove_wait': '5'}, '--foxglove-wait: give --foxglove [PORT] too'),
])
def test_bad_launch_arguments_are_one_usage_error_each(arguments, says, tmp_path, capsys):
    module = load_launch_file()
    with pytest.raises(UsageError) as exc:
        module.processes(arguments, tmp_path)
    assert says in str(exc.value) and '\n' not in str(exc.value)
    assert 'Traceback' not in capsys.readouterr().err
