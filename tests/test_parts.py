"""Parts of one run started separately (as on several hosts, here on one), degraded runs, and a run that never starts."""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from node_logs import wait_for_the_evaluator_to_join

from mtd_bringup.launch import parse_nodes
from mtd_bringup.processes import Discovery, DomainLease
from mtd_core.engine import run_once
from mtd_core.scenario import load_scenario
from mtd_interfaces import auth

STEPS, WARMUP, SEED = 120, 30, 4
RUN = ['--algorithm', 'sj', '--case', 'unknown', '--steps', str(STEPS), '--warmup', str(WARMUP)]


def _launch(*args, key, domain, seed=SEED):
    # A part that fails keeps its node logs under TMPDIR: the test's own directory. (With --domain-id
    # it leases no domain, whose locks are under TMPDIR too.)
    env = {k: v for k, v in os.environ.items() if not k.startswith('ROS_')} | {'TMPDIR': str(Path(key).parent)}
    return subprocess.Popen([sys.executable, '-m', 'mtd_bringup.cli', 'launch', *RUN, '--seed', str(seed), '--no-bag',
                             '--run-key-file', str(key), '--domain-id', str(domain), *args],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def _lines(text):
    return [line for line in text.splitlines() if line.strip()]


def test_node_lists_and_discovery_specs_parse_or_say_what_is_wrong():
    assert parse_nodes('world,evaluator,agent:0-2,agent:4', 5) == ['world', 'evaluator', 'agent_0', 'agent_1',
                                                                     'agent_2', 'agent_4']
    for bad in ('agent:3-7', 'agent:x', 'robot', 'agent:2,agent:1-2', 'agent:3-1', ''):
        with pytest.raises(ValueError):
            parse_nodes(bad, 5)
    assert Discovery.parse('subnet').env() == {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}
    assert Discovery.parse('server=10.0.0.1:11811,10.0.1.1:11812').env()['ROS_DISCOVERY_SERVER'] == \
        '10.0.0.1:11811;10.0.1.1:11812'
    for bad in ('server=', 'server=host:11811', 'server=10.0.0.1:0', 'lan', 'server=10.0.0.1'):
        with pytest.raises(ValueError):
            Discovery.parse(bad)


@pytest.mark.parametrize('args, says', [
    (['--nodes', 'agent:9'], 'sensors 0 .. 4'),
    (['--nodes', 'world,world'], 'twice'),
    (['--discovery', 'server=somewhere'], 'IPv4ADDRESS:PORT'),
    (['--domain-id', '300'], '0 .. 232'),
])
def test_bad_part_flags_are_one_line_and_exit_2(args, says, tmp_path):
    key = auth.write_key_file(tmp_path / 'run.key')
    proc = _launch(*args, key=key, domain=7)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2 and len(_lines(err)) == 1 and says in err, err


def test_a_part_without_a_shared_key_is_refused_before_it_starts():
    proc = subprocess.run([sys.executable, '-m', 'mtd_bringup.cli', 'launch', *RUN, '--nodes', 'agent:0-4', '--no-bag'],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and 'run-key-file' in proc.stderr and len(_lines(proc.stderr)) == 1


def test_a_run_split_in_two_parts_equals_the_in_process_run(tmp_path, domain):
    key = auth.write_key_file(tmp_path / 'run.key')
    head = _launch('--nodes', 'world,evaluator', '--json', key=key, domain=domain)
    agents = _launch('--nodes', 'agent:0-4', key=key, domain=domain)
    out, err = head.communicate(timeout=300)
    agents_out, agents_err = agents.communicate(timeout=60)
    assert head.returncode == 0 and agents.returncode == 0, (err, agents_err)
    assert 'the host with the evaluator prints the result' in agents_out
    result = json.loads(out)
    sim = run_once(load_scenario('standard'), 'unknown', 'sj', SEED, 0, STEPS, WARMUP).summary()
    np.testing.assert_allclose(result['k'], np.round(sim.fractions, 6), atol=1e-9)
    assert result['degraded'] == [[]]


def test_a_run_missing_an_agent_is_degraded_exits_3_and_accept_degraded_exits_0(tmp_path, domain):
    key = auth.write_key_file(tmp_path / 'run.key')
    with DomainLease() as other:        # both runs side by side, each in its domain: the startup timeout waited once
        runs = [(accept, code, _launch('--nodes', 'world,evaluator,agent:0-3', '--startup-timeout', '30', '--json',
                                       *(['--accept-degraded'] if accept else []), key=key, domain=run_domain))
                for accept, code, run_domain in ((False, 3, domain), (True, 0, other.domain_id))]
        finished = [(accept, code, proc, *proc.communicate(timeout=300)) for accept, code, proc in runs]
    for accept, code, proc, out, err in finished:
        assert proc.returncode == code, err
        result = json.loads(out)
        assert result['degraded'] == [[{'sensor': 4, 'step': WARMUP, 'reason': 'never joined'}]]
        assert 'sensor 4 lost from step 30: never joined' in err
        if not accept:
            assert 'degraded: not a whole run' in err


def test_a_run_no_agent_joins_never_starts_and_names_the_likely_cause(tmp_path, domain):
    key = auth.write_key_file(tmp_path / 'run.key')
    proc = _launch('--nodes', 'world,evaluator', '--startup-timeout', '3', key=key, domain=domain)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 1 and len(_lines(err)) == 1, err
    assert 'no agent joined within 3 s' in err and 'LOCALHOST' in err
    assert 'k   fraction' not in out
    kept = re.search(r'\(node logs in (\S+)/\)$', err.strip())
    assert kept and Path(kept[1]).parent == tmp_path, err       # --no-bag: the failed run's logs are kept all the same
    assert sorted(p.name for p in Path(kept[1]).iterdir()) == ['evaluator.log', 'world.log']
    assert 'no agent joined within 3 s' in (Path(kept[1]) / 'world.log').read_text()


def test_agents_whose_parameters_disagree_with_the_world_say_so_and_stop(tmp_path, domain):
    key = auth.write_key_file(tmp_path / 'run.key')
    head = _launch('--nodes', 'world,evaluator', '--agent-timeout', '2.0', '--accept-degraded', '--json',
                   key=key, domain=domain)
    agents = _launch('--nodes', 'agent:0-4', key=key, domain=domain, seed=SEED + 1)
    agents_out, agents_err = agents.communicate(timeout=300)
    out, err = head.communicate(timeout=300)
    assert agents.returncode == 1 and len(_lines(agents_err)) == 1, agents_err
    assert 'disagree with the run' in agents_err and f'seed {SEED + 1} here, {SEED} in the world' in agents_err
    assert {d['sensor'] for d in json.loads(out)['degraded'][0]} == set(range(5))


def test_agents_stop_on_their_own_when_their_world_goes_silent(tmp_path, domain):
    key = auth.write_key_file(tmp_path / 'run.key')
    long_run = ['--steps', '5000', '--agent-timeout', '2.0']        # the last --steps wins
    head = _launch('--nodes', 'world,evaluator', *long_run, key=key, domain=domain)
    agents = _launch('--nodes', 'agent:0-4', *long_run, key=key, domain=domain)
    wait_for_the_evaluator_to_join(head)    # a fixed 12 s came before the first step at load average 35
    time.sleep(5)       # the run is under way; its world and evaluator die with their launcher
    os.killpg(head.pid, signal.SIGKILL)
    head.communicate()
    started = time.monotonic()
    agents_out, agents_err = agents.communicate(timeout=120)
    assert agents.returncode == 1 and len(_lines(agents_err)) == 1, agents_err
    assert 'no word from the world for 6 s' in agents_err
    assert time.monotonic() - started < 30


def test_a_part_with_another_key_is_refused_and_the_refusal_is_reported(tmp_path, domain):
    key, other = auth.write_key_file(tmp_path / 'run.key'), auth.write_key_file(tmp_path / 'other.key')
    head = _launch('--nodes', 'world,evaluator', '--startup-timeout', '20', key=key, domain=domain)
    agents = _launch('--nodes', 'agent:0-4', key=other, domain=domain)
    out, err = head.communicate(timeout=300)
    os.killpg(agents.pid, signal.SIGINT)
    agents.communicate(timeout=60)
    assert head.returncode == 1 and len(_lines(err)) == 1, err
    assert 'read the obstacle map but never joined' in err and 'key file' in err


def _fast_discovery_servers(port):
    out = subprocess.run(['pgrep', '-f', f'fast-discovery-server .*-p {port}'], capture_output=True, text=True).stdout
    return out.split()


@pytest.mark.parametrize('stop', [signal.SIGINT, signal.SIGTERM, signal.SIGKILL])
def test_the_discovery_server_stops_with_mtd_however_mtd_is_stopped(stop):
    port = 20000 + os.getpid() % 10000
    proc = subprocess.Popen([sys.executable, '-m', 'mtd_bringup.cli', 'discovery-server', '--listen', '127.0.0.1',
                             '--port', str(port)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert 'server 0 on 127.0.0.1' in proc.stdout.readline()
    deadline = time.monotonic() + 10
    while not _fast_discovery_servers(port) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _fast_discovery_servers(port)
    proc.send_signal(stop)
    proc.communicate(timeout=30)
    assert proc.returncode == (0 if stop != signal.SIGKILL else -signal.SIGKILL)
    deadline = time.monotonic() + 5
    while _fast_discovery_servers(port) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _fast_discovery_servers(port)
