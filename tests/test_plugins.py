"""Plugin algorithms: the example package pip-installed into the venv, and broken plugins that must not hurt.

Everything runs through the `mtd` command in new processes, as a user runs
it: the registry of a process is read once, so only a new process sees a
package installed after it started.
"""

import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from mtd_core.algorithms import plugins
from mtd_core.algorithms.base import Algorithm

EXAMPLE = Path(__file__).resolve().parents[1] / 'examples' / 'mtd-greedy'
RUN = ('--case', 'unknown', '--steps', '150', '--warmup', '50', '--seed', '4')


def mtd(*args, env=None, timeout=600):
    return subprocess.run([sys.executable, '-m', 'mtd_bringup.cli', *args], capture_output=True, text=True,
                          timeout=timeout, env=env)


def pip(*args):
    proc = subprocess.run([sys.executable, '-m', 'pip', '--disable-pip-version-check', *args],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr


@pytest.fixture(scope='module')
def greedy(tmp_path_factory):
    """examples/mtd-greedy pip-installed into this venv (from a copy, so the tree gets no build files)."""
    copy = tmp_path_factory.mktemp('example') / 'mtd-greedy'
    shutil.copytree(EXAMPLE, copy)
    pip('install', '--quiet', '--no-deps', '--no-build-isolation', str(copy))
    yield 'greedy'
    pip('uninstall', '--quiet', '--yes', 'mtd-greedy')


def test_the_example_is_about_fifty_lines_and_its_entry_point_names_its_class():
    code = (EXAMPLE / 'mtd_greedy' / '__init__.py').read_text()
    assert len(code.splitlines()) <= 60
    assert 'greedy = "mtd_greedy:GreedyFollower"' in (EXAMPLE / 'pyproject.toml').read_text()


def test_the_installed_example_runs_in_process_and_distributed_with_equal_results(greedy):
    sim = mtd('sim', '--algorithm', greedy, *RUN, '--json')
    assert sim.returncode == 0, sim.stderr
    launch = mtd('launch', '--algorithm', greedy, *RUN, '--no-bag', '--json')
    assert launch.returncode == 0, launch.stderr
    a, b = json.loads(sim.stdout), json.loads(launch.stdout)
    assert b['degraded'] == [[]] and b['dead'] == [[]] and b['node_exits'] == [[]]
    assert (a['k'], a['A']) == (b['k'], b['A'])
    assert a['algorithm'] == b['algorithm'] == 'greedy'
    listed = mtd('algorithms').stdout
    origin = r"plugin algorithm 'greedy' \(mtd_greedy:GreedyFollower from mtd-greedy 0\.1\.0\)"
    assert re.search(rf'^greedy +none +nothing +{origin}$', listed, re.M), listed
    # It is the plugin that ran: a follower sees more than the random walk it falls back on.
    walk = json.loads(mtd('sim', '--algorithm', 'random', *RUN, '--json').stdout)
    assert a['k'] != walk['k']


def test_the_installed_example_runs_in_the_grid_the_bandwidth_and_the_report(greedy, tmp_path):
    grid = mtd('experiments', '--algorithms', greedy, 'parker', '--configs', 'standard', '--runs', '2',
               '--steps', '60', '--warmup', '20', '--jobs', '1', '--out', str(tmp_path / 'grid'))
    assert grid.returncode == 0, grid.stderr
    table = (tmp_path / 'grid' / 'table2.md').read_text()
    assert '| greedy (K) |' in table and '| greedy (U) |' in table and '| Parker (K) |' in table
    assert 'greedy' in (tmp_path / 'grid' / 'table2.csv').read_text()
    bandwidth = mtd('bandwidth', '--algorithms', greedy, '--runs', '1', '--steps', '40', '--rates', '0.1',
                    '--sources', '2', '--sensors', '5', '--out', str(tmp_path / 'bw'))
    assert bandwidth.returncode == 0, bandwidth.stderr
    # It declares shares = () and sends its peers nothing: 0.0 bytes per step.
    assert re.search(r'^greedy +5 +2 +0\.1 +[0-9.]+ +0\.0 ', bandwidth.stdout, re.M), bandwidth.stdout
    bag = tmp_path / 'greedy.mcap'
    assert mtd('sim', '--algorithm', greedy, *RUN, '--bag', str(bag)).returncode == 0
    report = mtd('report', str(bag))
    assert report.returncode == 0, report.stderr
    assert 'unknown / greedy' in report.stdout


BROKEN = {
    'missing': ('no_such_module_mtd:Thing', "does not import: ModuleNotFoundError: No module named 'no_such_module_mtd'"),
    'raises': ('badplugs.raises:Thing', 'does not import: RuntimeError: configured wrong'),
    'notalgo': ('badplugs:NotAnAlgorithm', 'not a subclass of mtd_core.algorithms.base.Algorithm'),
    'misnamed': ('badplugs:Misnamed', "its class says name = 'other'"),
    'nodecide': ('badplugs:NoDecide', 'does not implement decide(obs)'),
    'parker': ('badplugs:Crashes', "the name 'parker' is taken by a bundled algorithm"),
    'crashes': ('badplugs:Crashes', 'failed in decide() at step 50, sensor 0: ZeroDivisionError: division by zero'),
    'nan': ('badplugs:NotFinite', 'failed in decide() at step 50, sensor 0: returned [nan, 0.0], not a finite (dx, dy)'),
    'liar': ('badplugs:Liar', 'failed in message() at step 50, sensor 0: sent a message, but its class declares '
                              'shares = ()'),
}
BADPLUGS = '''
    import numpy as np

    from mtd_core.algorithms.base import Algorithm
    from mtd_core.packets import PeerMessage


    class NotAnAlgorithm:
        name = 'notalgo'


    class Still(Algorithm):
        def decide(self, obs):
            return np.zeros(2)


    class Misnamed(Still):
        name = 'other'


    class NoDecide(Algorithm):
        name = 'nodecide'


    class Crashes(Algorithm):
        name = 'crashes'

        def decide(self, obs):
            return 1 / 0


    class NotFinite(Still):
        name = 'nan'

        def decide(self, obs):
            return np.array([np.nan, 0.0])


    class Liar(Still):
        name = 'liar'

        def message(self, obs):
            return PeerMessage(sensor_id=obs.sensor_id, step=obs.step, position=tuple(obs.position))


    class Silent(Liar):
        """Shares its position, but sensor 2 says nothing at step 60: its peers wait for it in vain at 61."""
        name = 'silent'
        shares = ('position',)

        def message(self, obs):
            return None if (obs.sensor_id, obs.step) == (2, 60) else super().message(obs)
'''


@pytest.fixture(scope='module')
def broken_env(tmp_path_factory):
    """An environment in which a distribution `badplugs` registers every broken plugin of BROKEN."""
    root = tmp_path_factory.mktemp('badplugs')
    (root / 'badplugs').mkdir()
    (root / 'badplugs' / '__init__.py').write_text(textwrap.dedent(BADPLUGS))
    (root / 'badplugs' / 'raises.py').write_text("raise RuntimeError('configured\\nwrong')\n")
    info = root / 'badplugs-0.1.dist-info'
    info.mkdir()
    (info / 'METADATA').write_text('Metadata-Version: 2.1\nName: badplugs\nVersion: 0.1\n')
    (info / 'entry_points.txt').write_text('[mtd.algorithms]\n' + ''.join(
        f'{name} = {target}\n' for name, (target, _) in BROKEN.items()) + 'silent = badplugs:Silent\n')
    return {**os.environ, 'PYTHONPATH': os.pathsep.join([str(root), os.environ.get('PYTHONPATH', '')])}


@pytest.mark.parametrize('name', sorted(n for n in BROKEN if n != 'parker'))
def test_a_broken_plugin_is_one_line_naming_it_and_exit_2(broken_env, name):
    proc = mtd('sim', '--algorithm', name, *RUN, env=broken_env)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and 'Traceback' not in proc.stderr, proc.stderr
    assert f"plugin algorithm '{name}' (" in lines[0] and 'from badplugs 0.1)' in lines[0]
    assert BROKEN[name][1] in lines[0]


def test_broken_plugins_leave_the_bundled_algorithms_working(broken_env, tmp_path):
    """'parker' is also claimed by a plugin: the bundled one keeps the name and runs as without the plugins."""
    args = ('sim', '--algorithm', 'parker', *RUN, '--json')
    with_broken, clean = mtd(*args, env=broken_env), mtd(*args)
    assert with_broken.returncode == 0, with_broken.stderr
    assert with_broken.stdout == clean.stdout
    listed = mtd('algorithms', env=broken_env)
    assert listed.returncode == 0 and re.search(r'^parker +implicit +position +bundled$', listed.stdout, re.M)
    assert f'{len(BROKEN) - 3} installed plugin(s) not loaded:' in listed.stdout   # crashes, nan, liar fail when run
    assert "plugin algorithm 'parker' (badplugs:Crashes from badplugs 0.1): the name 'parker' is taken" in listed.stdout
    grid = mtd('experiments', '--algorithms', 'crashes', 'parker', '--configs', 'standard', '--runs', '1',
               '--steps', '30', '--warmup', '10', '--jobs', '1', '--out', str(tmp_path), env=broken_env)
    assert grid.returncode != 0 and 'Traceback' not in grid.stderr
    assert "plugin algorithm 'crashes'" in grid.stderr


def test_a_plugin_failing_in_an_agent_makes_a_degraded_run_that_names_it(broken_env):
    proc = mtd('launch', '--algorithm', 'crashes', *RUN, '--no-bag', '--agent-timeout', '2', env=broken_env)
    assert proc.returncode == 3, proc.stdout + proc.stderr
    assert 'Traceback' not in proc.stdout + proc.stderr
    assert ("DEGRADED: agent 0 exited with code 2: mtd_sensor_agent: error: plugin algorithm 'crashes' "
            "(badplugs:Crashes from badplugs 0.1) failed in decide() at step 50, sensor 0") in proc.stdout


def test_a_plugin_that_leaves_out_a_message_its_peers_wait_for_makes_a_degraded_run(broken_env):
    """In-process its peers decide with what came; distributed they wait peer_timeout for it, and the run says so."""
    assert mtd('sim', '--algorithm', 'silent', *RUN, env=broken_env).returncode == 0
    proc = mtd('launch', '--algorithm', 'silent', *RUN, '--no-bag', '--agent-timeout', '2', env=broken_env)
    assert proc.returncode == 3, proc.stdout + proc.stderr
    for sensor in (0, 1, 3, 4):
        assert (f'sensor {sensor} decided step 61 without the messages of peers [2] (later than peer_timeout): '
                'the run is not the one mtd sim gives') in proc.stdout, proc.stdout


def test_the_interface_check_names_what_is_wrong():
    class Fine(Algorithm):
        name = 'fine'
        defaults = {'gain': 1.0}
        ranges = {'gain': (0.0, 2.0)}

        def decide(self, obs):
            return (0.0, 0.0)

    assert plugins.interface_problem('fine', Fine) is None
    for change, words in [({'cooperation': 'telepathic'}, 'cooperation must be one of'),
                          ({'shares': ('thoughts',)}, 'shares must be a tuple of position, plan, targets'),
                          ({'defaults': {'gain': 'high'}}, 'defaults must map names'),
                          ({'ranges': {'speed': (0, 1)}}, 'ranges must map parameters of defaults'),
                          ({'compiled': 'yes'}, "compiled must be True or False, got 'yes'")]:
        assert words in plugins.interface_problem('fine', type('Bad', (Fine,), change))
