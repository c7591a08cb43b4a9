"""One run over several hosts (network namespaces with their own /dev/shm), each host starting its part with `mtd launch`.

The hosts reach each other only over their veths; the tests need root (skipped otherwise) and clean up
every namespace and process however they end (tests/netns.py).
"""

import json
import subprocess
import sys
import time
from pathlib import Path

import netns
import numpy as np
import pytest
from node_logs import wait_for_the_evaluator_to_join

from mtd_core.engine import run_once
from mtd_core.scenario import load_scenario
from mtd_interfaces import auth

STEPS, WARMUP, SEED = 150, 30, 4
CUT_STEPS = 10000            # the cut-off test's run: still under way 25 s in, on a fast host
RUN = ['--algorithm', 'sj', '--case', 'unknown', '--warmup', str(WARMUP), '--seed', str(SEED)]


@pytest.fixture(autouse=True)
def _root_only():
    netns.skip_unless_root()
    netns.sweep_stale()


def _part(host, nodes, key, domain, discovery, *extra, steps=STEPS):
    """This host's part of the run: `mtd launch --nodes NODES` in the host, output piped."""
    argv = [sys.executable, '-m', 'mtd_bringup.cli', 'launch', *RUN, '--steps', str(steps), '--nodes', nodes,
            '--run-key-file', str(key), '--domain-id', str(domain), '--discovery', discovery, '--no-bag', *extra]
    env = dict(netns.dds_env(domain), TMPDIR=str(Path(key).parent))    # where a failed part keeps its node logs
    return host.popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _sim_k():
    sim = run_once(load_scenario('standard'), 'unknown', 'sj', SEED, 0, STEPS, WARMUP).summary()
    return np.round(sim.fractions, 6)


def _three_hosts(net, key, domain, discovery, *extra, steps=STEPS):
    a, b, c = net.hosts
    return (_part(a, 'world,evaluator', key, domain, discovery, '--json', *extra, steps=steps),
            _part(b, 'agent:0-2', key, domain, discovery, *extra, steps=steps),
            _part(c, 'agent:3-4', key, domain, discovery, *extra, steps=steps))


def _assert_whole_and_equal_to_sim(head, agents):
    """The head host's run is whole (every part exited 0, no sensor lost) and its k equals `mtd sim`'s."""
    code, out, err = head
    assert code == 0 and all(c == 0 for c, _, _ in agents), (err, agents)
    result = json.loads(out)
    assert result['degraded'] == [[]] and result['dead'] == [[]]
    np.testing.assert_allclose(result['k'], _sim_k(), atol=1e-9)


def _finish(procs, timeout):
    outs = []
    for proc in procs:
        out, err = proc.communicate(timeout=timeout)
        outs.append((proc.returncode, out, err))
    return outs


def test_three_hosts_on_one_subnet_equal_the_in_process_run(tmp_path, domain):
    key = auth.write_key_file(tmp_path / 'run.key')
    with netns.Network(3) as net:
        head, *agents = _finish(_three_hosts(net, key, domain, 'subnet'), 300)
    _assert_whole_and_equal_to_sim(head, agents)


def test_two_subnets_through_a_router_with_the_discovery_server_equal_the_in_process_run(tmp_path, domain):
    key = auth.write_key_file(tmp_path / 'run.key')
    with netns.Network(2, 1) as net:
        a = net.hosts[0]
        server = a.popen([sys.executable, '-m', 'mtd_bringup.cli', 'discovery-server', '--listen', a.address],
                         env=netns.dds_env(domain), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        assert 'server 0 on' in server.stdout.readline()
        head, *agents = _finish(_three_hosts(net, key, domain, f'server={a.address}:11811'), 300)
        netns.stop(server)
    _assert_whole_and_equal_to_sim(head, agents)


def test_a_host_cut_off_longer_than_the_agent_timeout_degrades_the_run_and_every_process_exits(tmp_path, domain):
    key = auth.write_key_file(tmp_path / 'run.key')
    with netns.Network(3) as net:
        # Long enough to be under way at the cut on a fast host: at 2000 steps the compiled kernels' lockstep
        # had finished the run before it (exit 0, no cut at all).
        procs = _three_hosts(net, key, domain, 'subnet', '--agent-timeout', '2.0', steps=CUT_STEPS)
        wait_for_the_evaluator_to_join(procs[0])       # a fixed 15 s came before the first step at load average 35
        time.sleep(5)                   # the world sees it, and its first steps are out: the run is under way
        net.hosts[2].link(False)
        time.sleep(10)                  # > agent_timeout (2 s) and > the agents' silent-world limit (6 s)
        net.hosts[2].link(True)
        (code, out, err), (b_code, _, b_err), (c_code, _, c_err) = _finish(procs, 300)
    result = json.loads(out)
    lost = result['degraded'][0]
    assert code == 3 and 'degraded: not a whole run' in err, err
    # Lost by one timeout: a cut in the middle of a step lets one answer it and fall silent after.
    assert [d['sensor'] for d in lost] == [3, 4] and abs(lost[0]['step'] - lost[1]['step']) <= 1, lost
    assert min(d['step'] for d in lost) > WARMUP
    first, later = sorted(lost, key=lambda d: d['step'])
    assert 'no command within 2.0 s' in first['reason'], lost
    later_says = 'no command within 2.0 s' if later['step'] == first['step'] else 'silent for'
    assert later_says in later['reason'], lost
    assert b_code == 0, b_err
    # The healthy agents' traffic is metered exactly: one peer message and one command a step each.
    metered = {(row['class'], row['sender']): row['messages'] for row in result['bandwidth'][0]}
    for sensor in range(3):
        assert metered[('agent-to-agent', sensor)] == metered[('agent-to-world', sensor)] == CUT_STEPS, metered
    assert c_code == 1 and ('no word from the world' in c_err or 'declared sensor' in c_err), c_err


def test_ten_percent_loss_each_way_changes_no_number_and_kills_no_agent(tmp_path, domain):
    key = auth.write_key_file(tmp_path / 'run.key')
    with netns.Network(3) as net:
        for host in net.hosts:
            host.loss(0.1)
        head, *agents = _finish(_three_hosts(net, key, domain, 'subnet'), 600)
    _assert_whole_and_equal_to_sim(head, agents)


def test_a_localhost_discovery_range_across_hosts_is_a_one_line_failure_not_a_result(tmp_path, domain):
    key = auth.write_key_file(tmp_path / 'run.key')
    with netns.Network(2) as net:
        head = _part(net.hosts[0], 'world,evaluator', key, domain, 'localhost', '--startup-timeout', '10')
        agents = _part(net.hosts[1], 'agent:0-4', key, domain, 'localhost')
        out, err = head.communicate(timeout=120)
        netns.stop(agents)
    lines = [line for line in err.splitlines() if line.strip()]
    assert head.returncode == 1 and len(lines) == 1, err
    assert 'no agent joined within 10 s' in lines[0] and 'LOCALHOST' in lines[0]
    assert 'fraction' not in out
    assert f'(node logs in {tmp_path}/mtd-launch-logs-' in lines[0]      # kept by the host, where the test looks
