"""The policy algorithm: a trained network run as an mtd algorithm, in process, in the grid and as ROS 2 agents.

Its numbers are the env's (the same network driving mtd_core.env), and
`mtd launch` gives `mtd sim`'s; a bad or missing weights file is one line
and exit 2 in every command and in the agent node.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from test_distributed import STEPS, WARMUP, _launch, _sim_counts

from mtd_bringup.processes import isolated_env, resolve_executable
from mtd_core.algorithms.policy import Network, save_weights
from mtd_core.encoding import FEATURES, Encoding
from mtd_core.engine import run_once
from mtd_core.env import MtdEnv
from mtd_core.scenario import load_scenario, scenario_yaml
from mtd_interfaces import auth

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / 'examples' / 'learned-policy' / 'weights.npz'
RUN = ('--case', 'unknown', '--steps', '120', '--warmup', '100', '--seed', '4')


def mtd(*args, cwd=None):
    return subprocess.run([sys.executable, '-m', 'mtd_bringup.cli', *args], capture_output=True, text=True,
                          timeout=900, cwd=cwd)


def scenario_file(tmp_path, weights, name='learned.yaml'):
    """The standard scenario with `algorithms.policy.weights: weights`, as a file (not checked: it may be bad)."""
    path = tmp_path / name
    path.write_text(scenario_yaml(load_scenario('standard'))
                    + yaml.safe_dump({'algorithms': {'policy': {'weights': str(weights)}}}))
    return path


@pytest.fixture(scope='module')
def flat_weights(tmp_path_factory):
    """A random two-layer network over the flat encoding with peers' targets: the other input the policy takes."""
    rng = np.random.default_rng(3)
    size = Encoding.flat_size(5, 4, 'targets')
    path = tmp_path_factory.mktemp('weights') / 'flat.npz'
    save_weights(path, [(rng.normal(0, 0.01, (size, 6)), rng.normal(0, 1, 6)), (rng.normal(0, 1, (6, 2)), np.zeros(2))],
                 input='flat', target_slots=4, share='targets')
    return path


@pytest.mark.parametrize('weights', ['example', 'flat'])
def test_the_policy_in_process_equals_its_network_driving_the_env(weights, flat_weights, tmp_path):
    path = EXAMPLE if weights == 'example' else flat_weights
    scenario = load_scenario(str(scenario_file(tmp_path, path)))
    network = Network(str(path))
    for case in ('known', 'unknown'):
        env = MtdEnv(scenario, case, target_slots=network.target_slots, share=network.share, steps=STEPS, warmup=WARMUP)
        obs, infos = env.reset(seed=6)
        counts = [infos['sensor_0']['counts']]
        while env.agents:
            inputs = {a: env.encoding.features(o) if network.input == 'features' else env.encoding.flatten(o)
                      for a, o in obs.items()}
            obs, _, _, _, infos = env.step({a: scenario.sensor_speed * network(x) for a, x in inputs.items()})
            counts.append(infos['sensor_0']['counts'])
        result = run_once(scenario, case, 'policy', 6, 0, STEPS, WARMUP, keep_trails=True)
        np.testing.assert_array_equal(np.array(counts), result.counts)
        assert not np.array_equal(result.trails[0], result.trails[-1]), 'the policy never moved'
        assert result.peer_bytes.min() > 0


def test_the_example_weights_take_the_hand_picked_features():
    network = Network(str(EXAMPLE))
    assert network.input == 'features' and network.layers[0][0].shape == (len(FEATURES), 2)


def test_the_policy_as_ros2_agents_equals_the_policy_in_process(tmp_path):
    path = str(scenario_file(tmp_path, EXAMPLE))
    scenario, summary = _launch(path, 'unknown', 'policy', 3)
    assert summary['complete'] and summary['dead'] == [], summary['events']
    np.testing.assert_array_equal(np.array(summary['counts']), _sim_counts(scenario, 'unknown', 'policy', 3))


def test_the_policy_runs_in_mtd_sim_and_mtd_experiments_from_a_relative_weights_path(tmp_path):
    (tmp_path / 'w.npz').write_bytes(EXAMPLE.read_bytes())
    scenario_file(tmp_path, 'w.npz')
    sim = mtd('sim', '--scenario', 'learned.yaml', '--algorithm', 'policy', *RUN, '--json', cwd=tmp_path)
    assert sim.returncode == 0, sim.stderr
    walk = mtd('sim', '--scenario', 'learned.yaml', '--algorithm', 'random', *RUN, '--json', cwd=tmp_path)
    assert json.loads(sim.stdout)['k'] != json.loads(walk.stdout)['k']
    grid = mtd('experiments', '--algorithms', 'policy', 'random', '--configs', 'standard', '--runs', '2',
               '--steps', '60', '--warmup', '100', '--jobs', '1', '--out', 'grid', '--set',
               'algorithms.policy.weights=w.npz', cwd=tmp_path)
    assert grid.returncode == 0, grid.stderr
    assert 'policy' in (tmp_path / 'grid' / 'table2.csv').read_text()


def _bad_weights(tmp_path):
    """{name: (weights value, what its one line says)}."""
    (tmp_path / 'text.npz').write_text('not a zip\n')
    np.savez(tmp_path / 'partial.npz', input=np.array('features'))
    save_weights(tmp_path / 'wide.npz', [(np.zeros((len(FEATURES) + 1, 2)), np.zeros(2))])
    save_weights(tmp_path / 'three.npz', [(np.zeros((len(FEATURES), 3)), np.zeros(3))])
    save_weights(tmp_path / 'nan.npz', [(np.full((len(FEATURES), 2), np.nan), np.zeros(2))])
    return {'missing': (tmp_path / 'nothing.npz', 'no such weights file'),
            'text': (tmp_path / 'text.npz', 'not a policy weights file'),
            'partial': (tmp_path / 'partial.npz', 'not a policy weights file'),
            'wide': (tmp_path / 'wide.npz', f'layer 0 takes {len(FEATURES) + 1} inputs, the features input'),
            'three': (tmp_path / 'three.npz', 'the last layer must give 2 outputs'),
            'nan': (tmp_path / 'nan.npz', 'not finite'),
            'unset': ('', 'missing: name the weights file')}


def _one_line(proc, text):
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and 'Traceback' not in proc.stderr, proc.stderr
    assert 'algorithms.policy.weights' in lines[0] and text in lines[0], lines[0]


def test_bad_or_missing_weights_are_one_line_and_exit_2_in_sim_launch_and_experiments(tmp_path):
    for name, (weights, text) in _bad_weights(tmp_path).items():
        path = scenario_file(tmp_path, weights, f'{name}.yaml') if weights else 'standard'
        _one_line(mtd('sim', '--scenario', str(path), '--algorithm', 'policy', *RUN), text)
        if name in ('missing', 'unset'):
            _one_line(mtd('launch', '--scenario', str(path), '--algorithm', 'policy', *RUN, '--no-bag'), text)
            _one_line(mtd('experiments', '--algorithms', 'policy', '--configs', 'standard', '--runs', '1',
                          '--out', str(tmp_path / 'grid'), *(['--set', f'algorithms.policy.weights={weights}']
                                                            if weights else [])), text)
    _one_line(mtd('experiments', '--algorithms', 'policy', '--configs', 'standard', '--runs', '1', '--out',
                  str(tmp_path / 'grid'), '--set', f'algorithms.policy.weights={tmp_path / "text.npz"}'),
              'not a policy weights file')


def test_an_agent_node_with_bad_weights_exits_2_with_one_line(tmp_path, domain):
    key = auth.write_key_file(tmp_path / 'run.key')
    for name in ('missing', 'wide'):
        weights, text = _bad_weights(tmp_path)[name]
        path = scenario_file(tmp_path, weights, f'{name}.yaml')
        proc = subprocess.run([str(resolve_executable('mtd_sensor_agent', 'agent')), '--ros-args',
                               '-p', f'scenario:={path}', '-p', 'algorithm:=policy', '-p', f'run_key_file:={key}'],
                              env=isolated_env(domain), capture_output=True, text=True, timeout=60)
        _one_line(proc, text)


def test_the_training_script_gives_the_same_weights_from_the_same_seed(tmp_path):
    """A short run of examples/learned-policy/train.py twice: the same seed, the same weights (and another seed, others)."""
    script = ROOT / 'examples' / 'learned-policy' / 'train.py'
    short = ('--iterations', '1', '--population', '3', '--elite', '1', '--episodes', '2', '--steps', '20', '--jobs', '1')
    for name, seed in (('a', 7), ('b', 7), ('c', 8)):
        proc = subprocess.run([sys.executable, str(script), *short, '--seed', str(seed), '--out', str(tmp_path / name)],
                              capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr
    a, b, c = (Network(str(tmp_path / f'{name}.npz')).layers[0][0] for name in 'abc')
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
