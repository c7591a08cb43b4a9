"""The network-namespace harness (tests/netns.py) itself, with real DDS between its hosts."""

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import netns
import pytest

PROBE = str(Path(__file__).with_name('netns_probe.py'))
PY = sys.executable


@pytest.fixture(scope='module', autouse=True)
def _root():
    netns.skip_unless_root()


class Lines:
    """A process's output lines as they come, read on a thread, so a test can wait for one."""

    def __init__(self, proc):
        self.proc, self.lines, self._cond = proc, [], threading.Condition()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append(line.strip())
                self._cond.notify_all()
        with self._cond:
            self.lines.append(None)
            self._cond.notify_all()

    def wait(self, predicate, timeout):
        """Wait until predicate(lines) holds; whether it did."""
        with self._cond:
            self._cond.wait_for(lambda: predicate(self.lines) or None in self.lines, timeout)
            return predicate(self.lines)

    def received(self):
        """The (sequence number, receive time) pairs of a listener."""
        return [(int(line.split()[1]), float(line.split()[2])) for line in list(self.lines)
                if line and line.startswith('recv ')]


def _start(host, mode, env, *args):
    proc = host.popen([PY, PROBE, mode, *map(str, args)], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                      text=True)
    return Lines(proc)


def _finish(lines, timeout):
    lines.proc.wait(timeout)
    lines.wait(lambda ls: None in ls, 5)
    return [line for line in lines.lines if line is not None]


def _exchange(talker, listener, env, count=20, timeout=20.0):
    """Listener on one host, talker on the other; the listener's and the talker's last lines."""
    sub = _start(listener, 'listen', env, '--count', count, '--timeout', timeout)
    pub = _start(talker, 'talk', env, '--count', count, '--match-timeout', timeout)
    sub_out, pub_out = _finish(sub, timeout + 15), _finish(pub, timeout + 30)
    return sub_out[-1], pub_out[-1], sub_out + pub_out


def _udp_loss(sender, receiver, count=2000):
    recv = _start(receiver, 'udp-recv', None)
    assert recv.wait(lambda ls: 'bound' in ls, 10)
    sender.run([PY, PROBE, 'udp-send', receiver.address, '--count', count])
    got = int(_finish(recv, 40)[-1].split()[1])
    return 1 - got / count


def test_one_subnet_dds_with_subnet_discovery(domain):
    with netns.Network(2) as net:
        a, b = net.hosts
        assert (a.address, b.address) == ('10.231.0.1', '10.231.0.2')
        sub_last, pub_last, out = _exchange(a, b, netns.dds_env(domain))
        assert (sub_last, pub_last) == ('done 20', 'acked True'), out
    assert netns.namespaces(net.prefix) == []


def test_two_subnets_through_the_router_with_a_discovery_server(domain):
    with netns.Network(1, 1) as net:
        a, b = net.hosts
        assert (a.address, b.address, net.router.address) == ('10.231.1.1', '10.231.2.1', '10.231.1.254')
        # Multicast does not cross the router: SUBNET discovery alone finds nobody.
        sub_last, pub_last, out = _exchange(a, b, netns.dds_env(domain), timeout=4)
        assert (sub_last, pub_last) == ('done 0', 'unmatched'), out
        with net.router.discovery_server() as server:
            assert server.locator == '10.231.1.254:11811'
            sub_last, pub_last, out = _exchange(a, b, netns.dds_env(domain, server.locator))
            assert (sub_last, pub_last) == ('done 20', 'acked True'), out
        assert server.proc.returncode == 0 and 'Server shut down' in server.output()
    assert netns.namespaces(net.prefix) == []


def test_localhost_discovery_does_not_cross_hosts(domain):
    with netns.Network(2) as net:
        a, b = net.hosts
        env = netns.dds_env(domain, discovery_range='LOCALHOST')
        far = _start(b, 'listen', env, '--count', 20, '--timeout', 6)
        near = _start(a, 'listen', env, '--count', 20, '--timeout', 20)
        pub = _start(a, 'talk', env, '--count', 20, '--match-timeout', 20)
        assert _finish(near, 30)[-1] == 'done 20'
        assert _finish(pub, 30)[-1] == 'acked True'
        assert _finish(far, 30)[-1] == 'done 0'
    assert netns.namespaces(net.prefix) == []


def test_link_down_stops_messages_and_link_up_resumes_them(domain):
    with netns.Network(2) as net:
        a, b = net.hosts
        env = netns.dds_env(domain)
        sub = _start(b, 'listen', env, '--timeout', 30)
        pub = _start(a, 'talk', env, '--rate', 20)
        assert sub.wait(lambda ls: sum(1 for line in ls if line and line.startswith('recv')) >= 10, 20), sub.lines
        a.link(False)
        down = time.monotonic()
        time.sleep(3.0)
        sent_while_down = max(int(line.split()[1]) for line in list(pub.lines) if line and line.startswith('sent'))
        a.link(True)
        up = time.monotonic()
        assert sub.wait(lambda ls: any(n > sent_while_down for n, _ in sub.received()), 15), sub.lines[-5:]
        # Reliable with a deep history: what was published during the outage arrives after it.
        assert sub.wait(lambda ls: {n for n, _ in sub.received()} >= set(range(1, sent_while_down + 1)), 15)
        netns.stop(pub.proc)
        netns.stop(sub.proc)
        arrivals = [t for _, t in sub.received()]
        assert not [t for t in arrivals if down + 0.2 < t < up], 'samples arrived while the link was down'
        assert min(t for t in arrivals if t > down) - up < 10
    assert netns.namespaces(net.prefix) == []


def test_loss_drops_that_fraction_each_way_and_reliable_dds_still_delivers(domain):
    with netns.Network(2) as net:
        a, b = net.hosts
        a.loss(0.1)
        to_b, to_a = _udp_loss(a, b), _udp_loss(b, a)
        assert 0.05 <= to_b <= 0.15 and 0.05 <= to_a <= 0.15, (to_b, to_a)
        sub_last, pub_last, out = _exchange(a, b, netns.dds_env(domain), count=200, timeout=30)
        assert (sub_last, pub_last) == ('done 200', 'acked True'), out[-5:]
        a.loss(0)
        assert _udp_loss(a, b) == 0.0
        assert 'bpf' not in a.run(['tc', 'filter', 'show', 'dev', 'eth0', 'egress']).stdout
    assert netns.namespaces(net.prefix) == []


def test_each_host_has_its_own_dev_shm(domain):
    with netns.Network(2) as net:
        a, b = net.hosts
        mark = f'mtdt-mark-{os.getpid()}'
        a.run(['sh', '-c', f'echo a > /dev/shm/{mark}'])
        assert a.run(['cat', f'/dev/shm/{mark}']).stdout == 'a\n', 'two processes on one host share it'
        assert b.run(['ls', '/dev/shm']).stdout == ''
        assert not Path('/dev/shm', mark).exists()
        b.run(['sh', '-c', f'echo b > /dev/shm/{mark}'])
        assert a.run(['cat', f'/dev/shm/{mark}']).stdout == 'a\n'
        # Fast DDS puts its shared-memory ports in the host's own /dev/shm.
        sub = _start(b, 'listen', netns.dds_env(domain), '--timeout', 10)
        assert sub.wait(lambda ls: 'listening' in ls, 20), sub.lines
        assert 'fastrtps_port' in b.run(['ls', '/dev/shm']).stdout
        assert a.run(['ls', '/dev/shm']).stdout.split() == [mark]
        netns.stop(sub.proc)
    assert netns.namespaces(net.prefix) == []


@pytest.mark.private_shm
def test_a_private_shm_test_runs_in_a_dev_shm_of_its_own():
    """Not the machine's (that of the worker that started it), and holding no file of another test."""
    machine = os.environ[netns.PRIVATE_SHM_ENV]
    assert os.stat('/dev/shm').st_dev != os.stat(f'/proc/{machine}/root/dev/shm').st_dev
    assert os.listdir('/dev/shm') == []


def test_a_failing_test_leaves_no_process_or_namespace():
    with pytest.raises(RuntimeError):
        with netns.Network(1, 1) as net:
            sleeper = net.hosts[0].popen(['sleep', '300'])
            raise RuntimeError('the test failed')
    assert sleeper.returncode is not None
    assert netns.namespaces(net.prefix) == []


def test_a_killed_run_is_swept_by_the_next():
    code = ('import sys, time; sys.path.insert(0, sys.argv[1]); import netns; net = netns.Network(2).__enter__(); '
            "net.hosts[1].popen(['sleep', '300']); print(net.prefix, flush=True); time.sleep(300)")
    child = subprocess.Popen([PY, '-c', code, str(Path(__file__).parent)], stdout=subprocess.PIPE, text=True)
    try:
        prefix = child.stdout.readline().strip()
        assert len(netns.namespaces(prefix)) == 3
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait()
    # Its processes in the hosts died with it (parent-death signal); only the namespaces are left.
    deadline = time.monotonic() + 5
    while any(netns.pids(ns) for ns in netns.namespaces(prefix)) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert [netns.pids(ns) for ns in netns.namespaces(prefix)] == [[], [], []]
    assert {prefix + n for n in ('h1', 'h2', 's1')} <= set(netns.sweep_stale())
    assert netns.namespaces(prefix) == []
