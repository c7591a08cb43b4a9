"""Several agents in one process (`mtd launch --agents-per-process K`, `ros2 run mtd_sensor_agent agents`), over real DDS."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from mtd_bringup.launch import degraded_lines, launch_run, node_commands, parse_nodes, process_plan
from mtd_bringup.processes import isolated_env, resolve_executable
from mtd_core.engine import run_once
from mtd_core.scenario import load_scenario, resolve_path
from mtd_interfaces import auth, topics

STEPS, WARMUP = 120, 30


def _lines(text):
    return [line for line in text.splitlines() if line.strip() and not line.startswith('[INFO]')]


def _plan(n_sensors, k, nodes=None):
    commands = node_commands('s.yaml', 'known', 'random', 1, 0, 10, 0, n_sensors, 'sum.json', None, 5.0, 'k.key')
    wanted = set(nodes) if nodes else {c[0] for c in commands}
    return [(name, exe, params.get('sensor_ids')) for name, _, exe, _, params in process_plan(commands, wanted, k)]


def test_groups_are_consecutive_sensor_ids_and_never_span_hosts():
    assert _plan(5, 2) == [('world', 'world', None), ('evaluator', 'evaluator', None), ('agents_0-1', 'agents', [0, 1]),
                           ('agents_2-3', 'agents', [2, 3]), ('agents_4-4', 'agents', [4])]
    assert [p[0] for p in _plan(5, 1)] == ['world', 'evaluator'] + [f'agent_{i}' for i in range(5)]
    # A host runs agents 0, 2, 3 and 4 (another runs 1): a group ends where this host's ids skip one.
    here = parse_nodes('agent:0,agent:2-4', 5)
    assert _plan(5, 3, here) == [('agents_0-0', 'agents', [0]), ('agents_2-4', 'agents', [2, 3, 4])]


def _children_of(pid):
    return psutil.Process(pid).children()


def test_a_launch_with_two_agents_per_process_equals_mtd_sim_and_runs_five_processes(tmp_path):
    scenario = load_scenario('standard')
    seen = {}

    def count(domain_id, procs):
        seen['names'] = sorted(procs.children)
        time.sleep(1.0)
        seen['children'] = [p.cmdline() for p in _children_of(os.getpid()) if p.pid in
                            {c.pid for c in procs.children.values()}]

    summary = launch_run(scenario, str(resolve_path('standard').resolve()), 'known', 'parker', 3, 0, STEPS, WARMUP,
                         None, on_start=count, keep_logs=tmp_path, agents_per_process=2)
    assert summary['complete'] and summary['dead'] == [] and summary.get('degraded', []) == [], summary['events']
    np.testing.assert_array_equal(np.array(summary['counts']),
                                  run_once(scenario, 'known', 'parker', 3, 0, STEPS, WARMUP).counts)
    assert seen['names'] == ['agents_0-1', 'agents_2-3', 'agents_4-4', 'evaluator', 'world']
    # 5 processes of this launcher, 3 of them the agents executable, none the one-agent executable.
    executables = sorted(Path(cmd[1] if 'python' in Path(cmd[0]).name else cmd[0]).name for cmd in seen['children'])
    assert executables == ['agents', 'agents', 'agents', 'evaluator', 'world'], seen['children']
    assert sum('sensor_ids:=[2,3]' in cmd for cmd in seen['children']) == 1
    # Each node of a group keeps its own name: its log lines carry it.
    log = (tmp_path / 'agents_2-3.log').read_text()
    assert '[mtd_agent_2]: sensor 2 runs parker' in log and '[mtd_agent_3]: sensor 3 runs parker' in log


def test_five_sj_agents_in_one_process_equal_mtd_sim_and_the_evaluator_hears_every_packet(tmp_path):
    """Every sensor in one process: the target packets between them stay in the process, and still reach the meter."""
    scenario = load_scenario('standard')
    summary = launch_run(scenario, str(resolve_path('standard').resolve()), 'unknown', 'sj', 4, 0, STEPS, WARMUP,
                         None, keep_logs=tmp_path, agents_per_process=5)
    assert summary['complete'] and summary['dead'] == [] and summary.get('degraded', []) == [], summary['events']
    assert not summary.get('short'), summary['events']
    np.testing.assert_array_equal(np.array(summary['counts']),
                                  run_once(scenario, 'unknown', 'sj', 4, 0, STEPS, WARMUP).counts)
    bandwidth = {(r['topic'], r['sender']): r['messages'] for r in summary['bandwidth']
                 if r['topic'] == topics.PEERS}
    assert bandwidth == {(topics.PEERS, i): STEPS for i in range(5)}    # the evaluator still hears them all


def _launch(*args):
    return subprocess.Popen([sys.executable, '-m', 'mtd_bringup.cli', 'launch', *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def test_a_killed_group_process_loses_all_its_sensors_and_the_run_is_degraded_exit_3():
    proc = _launch('--algorithm', 'random', '--steps', '6000', '--warmup', str(WARMUP), '--agent-timeout', '3.0',
                   '--agents-per-process', '2', '--no-bag', '--json')
    try:
        group = None
        deadline = time.monotonic() + 60
        while group is None and time.monotonic() < deadline:
            group = next((p for p in psutil.Process(proc.pid).children()
                          if any('sensor_ids:=[2,3]' in a for a in p.cmdline())), None)
            time.sleep(0.2)
        assert group is not None
        time.sleep(10.0)                # the run is under way (a start on 2 busy cores takes a few seconds)
        os.killpg(group.pid, signal.SIGKILL)
        out, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 3, err
    result = json.loads(out)
    assert sorted(d['sensor'] for d in result['degraded'][0]) == [2, 3]
    assert result['dead'] == [[2, 3]]
    assert 'sensor 2 lost' in err and 'sensor 3 lost' in err and 'degraded: not a whole run' in err
    lines = degraded_lines({'degraded': result['degraded'][0], 'complete': True, 'counts': []})
    assert len(lines) == 2


@pytest.mark.parametrize('value, message', [
    ('0', 'must be a positive whole number'), ('-2', 'must be a positive whole number'),
    ('two', 'must be a positive whole number'), ('1.5', 'must be a positive whole number'),
    ('65', 'must be at most 64'), ('6', '--agents-per-process 6: standard has 5 sensors'),
])
def test_a_bad_agents_per_process_is_one_line_and_exit_2(value, message):
    proc = subprocess.run([sys.executable, '-m', 'mtd_bringup.cli', 'launch', '--agents-per-process', value, '--no-bag'],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and len(_lines(proc.stderr)) == 1, proc.stderr
    assert message in proc.stderr and 'Traceback' not in proc.stderr


@pytest.mark.parametrize('params, message', [
    ([], 'parameter sensor_ids: missing'),
    (['-p', 'sensor_ids:=[1,1]'], 'names a sensor twice'),
    (['-p', 'sensor_ids:=abc'], 'must be a non-empty list of sensor ids'),
    (['-p', 'sensor_ids:=[0,9]'], 'parameter sensor_id: 9 is not a sensor of standard'),
    (['-p', 'sensor_ids:=[0,1]', '-r', '__node:=x'], 'remap nothing'),
    (['-p', 'sensor_ids:=[0,1]', '-p', 'scenario:=/nonexistent/bad.yaml'], '/nonexistent/bad.yaml'),
])
def test_the_agents_executable_refuses_bad_parameters_in_one_line(tmp_path, domain, params, message):
    key = auth.write_key_file(tmp_path / 'run.key')
    exe = str(resolve_executable('mtd_sensor_agent', 'agents'))
    proc = subprocess.run([exe, '--ros-args', *params, '-p', f'run_key_file:={key}'], env=isolated_env(domain),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and len(_lines(proc.stderr)) == 1, proc.stderr
    assert proc.stderr.startswith('mtd_agents: error: ') and message in proc.stderr


def test_fifty_sensors_run_distributed_two_processes_of_25_agents_and_equal_mtd_sim():
    """The sensors50 scenario (lambda x 10) with the random walk: about 40 s on 2 busy cores.

    Parker at 50 sensors is equal too but takes minutes (benchmarks/cost_growth.py, docs/benchmarks.md).
    """
    scenario = load_scenario('sensors50')
    summary = launch_run(scenario, str(resolve_path('sensors50').resolve()), 'known', 'random', 1, 0, scenario.steps,
                         scenario.warmup, None, agents_per_process=25)
    assert summary['complete'] and summary['dead'] == [] and summary.get('degraded', []) == [], summary['events']
    np.testing.assert_array_equal(np.array(summary['counts']),
                                  run_once(scenario, 'known', 'random', 1, 0, scenario.steps, scenario.warmup).counts)


def test_a_run_split_over_parts_groups_each_parts_agents_and_equals_mtd_sim(tmp_path, domain):
    """Agents 0, 2, 3, 4 in one part (K = 3: agents_0-0 and agents_2-4), agent 1 in another, the world in a third."""
    key = auth.write_key_file(tmp_path / 'run.key')
    env = {k: v for k, v in os.environ.items() if not k.startswith('ROS_')}
    run = ['--algorithm', 'sj', '--case', 'unknown', '--steps', str(STEPS), '--warmup', str(WARMUP), '--seed', '4',
           '--no-bag', '--run-key-file', str(key), '--domain-id', str(domain)]

    def part(*args):
        return subprocess.Popen([sys.executable, '-m', 'mtd_bringup.cli', 'launch', *run, *args], env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)

    head = part('--nodes', 'world,evaluator', '--json')
    grouped = part('--nodes', 'agent:0,agent:2-4', '--agents-per-process', '3')
    single = part('--nodes', 'agent:1')
    groups, deadline = [], time.monotonic() + 60
    while len(groups) < 2 and time.monotonic() < deadline:
        groups = sorted(a.split(':=')[1] for p in psutil.Process(grouped.pid).children() for a in p.cmdline()
                        if a.startswith('sensor_ids:='))
        time.sleep(0.2)
    out, err = head.communicate(timeout=300)
    for proc in (grouped, single):
        proc.communicate(timeout=60)
        assert proc.returncode == 0
    assert head.returncode == 0, err
    assert groups == ['[0]', '[2,3,4]']
    result = json.loads(out)
    sim = run_once(load_scenario('standard'), 'unknown', 'sj', 4, 0, STEPS, WARMUP).summary()
    np.testing.assert_allclose(result['k'], np.round(sim.fractions, 6), atol=1e-9)
    assert result['degraded'] == [[]]
