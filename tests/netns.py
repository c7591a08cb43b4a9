"""Hosts for multi-host tests: Linux network namespaces joined by veth pairs, bridges and a router.

`Network(n)` is one subnet 10.231.0.0/24 of n hosts (10.231.0.1 ..), each a namespace with `eth0`
plugged into a bridge that lives in its own switch namespace. `Network(n, m)` is two subnets,
10.231.1.0/24 and 10.231.2.0/24, whose switches a router namespace joins (10.231.1.254, 10.231.2.254,
ip_forward on there, default routes on the hosts); multicast does not cross it, so DDS there needs a
discovery server (`host.discovery_server()`). Only the namespaces are touched, never the root
namespace's interfaces or routes; interface names are per namespace, so they stay short (eth0, h1).

Every host has its own /dev/shm: a holder process per host owns a mount namespace with a private
tmpfs there, and every command joins it (nsenter), so processes on one host share memory and
processes on two hosts cannot, and Fast DDS between hosts has to go over UDP.

Namespaces are named `mtdt<pid>-<n>-<host>`. The context manager kills every process of its hosts
and deletes its namespaces however the test ends (a failure, Ctrl-C, SIGTERM: in the main thread it
turns SIGTERM into KeyboardInterrupt while it is open); each process also gets SIGKILL if the process that
started it dies, and `sweep_stale()` deletes what a SIGKILLed run (its pid gone) left behind.
Needs root, iproute2 (ip, tc) and util-linux (unshare, nsenter).
"""

import ctypes
import itertools
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

PREFIX = 'mtdt'
STOP_GRACE = 3.0
_LIBC = ctypes.CDLL(None, use_errno=True)
_PR_SET_PDEATHSIG = 1
_TC_ACT_OK, _TC_ACT_SHOT = 0, 2
_SKF_AD_RANDOM = 2**32 - 0x1000 + 56
_counter = itertools.count()


class NetnsError(Exception):
    """A command building or changing the network failed; the message has its stderr."""


def run_prefix():
    """The namespace-name prefix of every Network this process makes."""
    return f'{PREFIX}{os.getpid()}-'


def namespaces(prefix=PREFIX):
    """Names of the existing network namespaces that start with prefix."""
    out = subprocess.run(['ip', 'netns', 'list'], capture_output=True, text=True, check=True).stdout
    return [line.split()[0] for line in out.splitlines() if line.startswith(prefix)]


def skip_unless_root():
    """pytest.skip, with the reason, where namespaces cannot be made: not root, a tool missing, no CAP_SYS_ADMIN."""
    import pytest
    if os.geteuid() != 0:
        pytest.skip('network namespaces need root')
    missing = [tool for tool in ('ip', 'tc', 'unshare', 'nsenter') if shutil.which(tool) is None]
    if missing:
        pytest.skip(f'missing {", ".join(missing)} (packages iproute2, util-linux)')
    probe = subprocess.run(['unshare', '--net', '--mount', 'true'], capture_output=True, text=True)
    if probe.returncode != 0:
        pytest.skip(f'cannot make namespaces here: {probe.stderr.strip()}')


#: A fresh tmpfs on /dev/shm, in a mount namespace just unshared: a host's, or one test's.
_MOUNT_PRIVATE_SHM = 'mount -t tmpfs -o mode=1777 tmpfs /dev/shm'
#: Set in a test that `run_test_in_private_shm` runs, so it runs the test's body, not itself again: the pid of
#: the process that started it, in the machine's mount namespace (nsenter --target it, to reach that /dev/shm).
PRIVATE_SHM_ENV = 'MTD_TEST_IN_PRIVATE_SHM'


def run_test_in_private_shm(nodeid, rootdir, timeout=600):
    """Run one test (its pytest node id) in a mount namespace of its own, with a fresh tmpfs on /dev/shm.

    For the tests that sweep /dev/shm and judge what is left: in the machine's one /dev/shm, the
    participants and sweeps of `make test`'s other workers add and remove files under them. The
    network namespace is the machine's, so DDS isolation is still the leased domain's. Returns its
    outcome ('passed', 'skipped' or 'failed', from pytest's summary line) and pytest's output.
    """
    script = f'{_MOUNT_PRIVATE_SHM} && exec "$@"'
    proc = subprocess.run(
        ['unshare', '--mount', '--propagation', 'private', 'sh', '-c', script, 'sh',
         sys.executable, '-m', 'pytest', '-q', '-rs', '--no-header', '-p', 'no:xdist', '-p', 'no:cacheprovider', nodeid],
        cwd=rootdir, env={**os.environ, PRIVATE_SHM_ENV: str(os.getpid())}, stdin=subprocess.DEVNULL, capture_output=True,
        text=True, timeout=timeout, preexec_fn=_die_with_parent)
    output = (proc.stdout + proc.stderr).strip()
    summary = re.search(r'\b1 (passed|skipped)\b', output.splitlines()[-1] if output else '')
    return (summary.group(1) if proc.returncode == 0 and summary else 'failed'), output


def sweep_stale(prefix=PREFIX):
    """Delete the namespaces (and kill their processes) that runs which no longer exist left behind."""
    swept = []
    for name in namespaces(prefix):
        m = re.match(rf'{re.escape(prefix)}(\d+)-', name)
        if m and not _pid_alive(int(m.group(1))):
            _delete_namespace(name)
            swept.append(name)
    return swept


def _pid_alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    return True


def pids(ns):
    """The processes in network namespace ns."""
    out = subprocess.run(['ip', 'netns', 'pids', ns], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]


def _delete_namespace(name):
    for _ in range(3):
        found = pids(name)
        if not found:
            break
        for pid in found:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        time.sleep(0.05)
    subprocess.run(['ip', 'netns', 'delete', name], capture_output=True)


def _die_with_parent():
    """preexec_fn: SIGKILL when the starting thread dies, so a killed test run leaves no process behind."""
    _LIBC.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)


def _interrupt_on_sigterm(signum, frame):
    """KeyboardInterrupt, not SystemExit: pytest stops the session on it, after its teardowns."""
    raise KeyboardInterrupt(f'signal {signum}')


def _ip(*args):
    proc = subprocess.run(['ip', *args], capture_output=True, text=True)
    if proc.returncode != 0:
        raise NetnsError(f'ip {" ".join(args)}: {proc.stderr.strip()}')


def _in_ns(ns, *argv):
    proc = subprocess.run(['ip', 'netns', 'exec', ns, *argv], capture_output=True, text=True)
    if proc.returncode != 0:
        raise NetnsError(f'{" ".join(argv)} in {ns}: {proc.stderr.strip()}')


def stop(proc, sig=signal.SIGINT, grace=STOP_GRACE):
    """Signal a process group started by Host.popen, SIGKILL it after grace seconds; the return code."""
    if proc.poll() is None:
        _signal_group(proc, sig)
        try:
            proc.wait(grace)
        except subprocess.TimeoutExpired:
            pass
    _signal_group(proc, signal.SIGKILL)
    return proc.wait()


def _signal_group(proc, sig):
    try:
        os.killpg(proc.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def library_path():
    """LD_LIBRARY_PATH for the Fast DDS binaries of the venv: the ros wheels' bootstrapper sets it only in Python."""
    site = Path(sys.prefix) / 'lib' / f'python{sys.version_info.major}.{sys.version_info.minor}' / 'site-packages'
    parts = [str(Path(sys.prefix) / 'lib')] + sorted(str(p) for p in site.glob('ros_*.libs'))
    parts += [p for p in os.environ.get('LD_LIBRARY_PATH', '').split(os.pathsep) if p and p not in parts]
    return os.pathsep.join(parts)


def dds_env(domain_id, discovery_server=None, discovery_range='SUBNET', base=None):
    """The environment of a DDS process in a host.

    One subnet: automatic discovery over multicast (range SUBNET). Through the router: the discovery
    server's 'ADDR:PORT' (`DiscoveryServer.locator`). Whatever the test process itself was given for
    discovery (conftest.py keeps it on LOCALHOST) is replaced.
    """
    env = dict(os.environ if base is None else base)
    for var in ('ROS_LOCALHOST_ONLY', 'ROS_STATIC_PEERS', 'ROS_DISCOVERY_SERVER', 'ROS_SUPER_CLIENT'):
        env.pop(var, None)
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE=discovery_range, PYTHONUNBUFFERED='1',
               LD_LIBRARY_PATH=library_path())
    if os.environ.get('PYTHONPATH'):
        env['PYTHONPATH'] = os.environ['PYTHONPATH']
    if discovery_server:
        env['ROS_DISCOVERY_SERVER'] = discovery_server
    return env


class Link:
    """One veth pair: `iface` in the host's namespace, `port` (a bridge port) in the switch namespace."""

    def __init__(self, iface, switch, port, gateway=None):
        self.iface, self.switch, self.port, self.gateway = iface, switch, port, gateway


class Host:
    """One machine: a network namespace, a /dev/shm of its own, its links to switches."""

    def __init__(self, network, name, ns, address):
        self.network, self.name, self.ns, self.address = network, name, ns, address
        self.links = []
        self._holder = None

    def __repr__(self):
        return f'Host({self.name}, {self.address})'

    def _start_holder(self):
        """A process that keeps this host's mount namespace, with a fresh tmpfs on /dev/shm, alive."""
        script = f'{_MOUNT_PRIVATE_SHM} && echo ready && exec sleep infinity'
        self._holder = subprocess.Popen(
            ['ip', 'netns', 'exec', self.ns, 'unshare', '--mount', '--propagation', 'private', 'sh', '-c', script],
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
            preexec_fn=_die_with_parent)
        line = self._holder.stdout.readline()
        self._holder.stdout.close()
        if line.strip() != b'ready':
            err = self._holder.stderr.read().decode(errors='replace').strip()
            raise NetnsError(f'{self.ns}: could not mount a private /dev/shm: {err}')
        self._holder.stderr.close()

    def command(self, argv, cwd=None):
        """argv as run inside this host (its network and mount namespaces)."""
        return ['nsenter', f'--target={self._holder.pid}', '--net', '--mount', f'--wd={cwd or os.getcwd()}',
                '--', *map(str, argv)]

    def popen(self, argv, env=None, **kw):
        """Start argv in this host, in a session of its own; killed when the Network closes.

        As with Popen; stdin defaults to /dev/null. The process gets SIGKILL when the calling thread
        dies, so start processes from a thread that lives as long as the test.
        """
        kw.setdefault('stdin', subprocess.DEVNULL)
        kw.setdefault('start_new_session', True)
        proc = subprocess.Popen(self.command(argv, kw.pop('cwd', None)), env=env, preexec_fn=_die_with_parent, **kw)
        self.network.processes.append(proc)
        return proc

    def run(self, argv, env=None, timeout=30.0, check=True, **kw):
        """Run argv in this host to the end; a CompletedProcess with text stdout and stderr."""
        kw.setdefault('stdout', subprocess.PIPE)
        kw.setdefault('stderr', subprocess.PIPE)
        kw.setdefault('text', True)
        proc = self.popen(argv, env=env, **kw)
        try:
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            stop(proc, signal.SIGKILL)
            raise
        done = subprocess.CompletedProcess(proc.args, proc.returncode, out, err)
        if check:
            done.check_returncode()
        return done

    def link(self, up):
        """Plug (True) or pull (False) this host's cables: both ends of each veth; routes come back on up."""
        state = 'up' if up else 'down'
        for link in self.links:
            _ip('-n', self.ns, 'link', 'set', link.iface, state)
            _ip('-n', link.switch, 'link', 'set', link.port, state)
            if up and link.gateway:
                _ip('-n', self.ns, 'route', 'replace', 'default', 'via', link.gateway, 'dev', link.iface)

    def loss(self, fraction):
        """Drop this fraction of the packets each way on each of the host's links; 0 removes the filters.

        tc clsact with a classic BPF filter in direct-action mode: `ld rand; if A > K return TC_ACT_OK
        else return TC_ACT_SHOT`, K = fraction * 2**32, on egress of the host end and of the switch end.
        Direct action, not `action drop`, because kernels without act_gact (this one) cannot load that.
        """
        if not 0.0 <= fraction <= 1.0:
            raise ValueError(f'loss fraction {fraction} is not in [0, 1]')
        threshold = min(round(fraction * 2**32), 2**32 - 1)
        code = f'4,32 0 0 {_SKF_AD_RANDOM},37 0 1 {threshold},6 0 0 {_TC_ACT_OK},6 0 0 {_TC_ACT_SHOT}'
        for ns, dev in [(end_ns, end) for link in self.links for end_ns, end in
                        ((self.ns, link.iface), (link.switch, link.port))]:
            subprocess.run(['ip', 'netns', 'exec', ns, 'tc', 'qdisc', 'del', 'dev', dev, 'clsact'], capture_output=True)
            if fraction > 0:
                _in_ns(ns, 'tc', 'qdisc', 'add', 'dev', dev, 'clsact')
                _in_ns(ns, 'tc', 'filter', 'add', 'dev', dev, 'egress', 'bpf', 'da', 'bytecode', code)

    def discovery_server(self, port=11811, server_id=0):
        """A Fast DDS discovery server listening on this host's address, started."""
        return DiscoveryServer(self, port, server_id).start()


class DiscoveryServer:
    """fast-discovery-server itself (the `fastdds discovery` wrapper, when killed, leaves it running)."""

    def __init__(self, host, port=11811, server_id=0):
        self.host, self.port, self.server_id = host, port, server_id
        self.locator = f'{host.address}:{port}'
        self.proc = self.log = None

    def start(self, timeout=10.0):
        """Start the server; return once it says it is running (its output goes to self.log)."""
        exe = Path(sys.prefix) / 'bin' / 'fast-discovery-server'
        env = {k: v for k, v in os.environ.items() if not k.startswith('ROS_')}
        env['LD_LIBRARY_PATH'] = library_path()
        self.log = tempfile.TemporaryFile()
        self.proc = self.host.popen([exe, '-i', self.server_id, '-l', self.host.address, '-p', self.port], env=env,
                                    stdout=self.log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and self.proc.poll() is None:
            if 'Server is running' in self.output():
                return self
            time.sleep(0.05)
        stop(self.proc)
        raise NetnsError(f'fast-discovery-server on {self.locator} did not start: {self.output().strip()}')

    def output(self):
        self.log.seek(0)
        return self.log.read().decode(errors='replace')

    def stop(self, grace=STOP_GRACE):
        """SIGINT (the server shuts down on it), SIGKILL if it has not after grace seconds; the return code."""
        return stop(self.proc, signal.SIGINT, grace)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


class Network:
    """Hosts in one subnet (`Network(3)`) or in two subnets through a router (`Network(2, 1)`)."""

    def __init__(self, *sizes):
        sizes = sizes or (2,)
        if len(sizes) not in (1, 2) or not all(1 <= n <= 250 for n in sizes):
            raise ValueError(f'Network takes one or two subnet sizes of 1 to 250 hosts, not {sizes}')
        self.sizes = sizes
        self.prefix = f'{run_prefix()}{next(_counter)}-'
        self.hosts, self.subnets, self.router, self.switches = [], [], None, []
        self.processes = []
        self._namespaces = []
        self._saved_sigterm = None

    @property
    def routed(self):
        return len(self.sizes) == 2

    def __enter__(self):
        sweep_stale()
        if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
            # A CI timeout sends SIGTERM, which would end Python without unwinding this `with`.
            self._saved_sigterm = signal.signal(signal.SIGTERM, _interrupt_on_sigterm)
        try:
            self._build()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc):
        self.close()

    def _namespace(self, name):
        ns = self.prefix + name
        _ip('netns', 'add', ns)
        self._namespaces.append(ns)
        _ip('-n', ns, 'link', 'set', 'lo', 'up')
        return ns

    def _build(self):
        n = 0
        for s, size in enumerate(self.sizes):
            net = f'10.231.{s + 1 if self.routed else 0}'
            switch = self._namespace(f's{s + 1}')
            self.switches.append(switch)
            _ip('-n', switch, 'link', 'add', 'br0', 'type', 'bridge', 'mcast_snooping', '0')
            _ip('-n', switch, 'link', 'set', 'br0', 'up')
            gateway = f'{net}.254' if self.routed else None
            subnet = []
            for i in range(size):
                n += 1
                host = Host(self, f'h{n}', self._namespace(f'h{n}'), f'{net}.{i + 1}')
                self._plug(host, 'eth0', switch, host.name, f'{host.address}/24', gateway)
                subnet.append(host)
            self.subnets.append(subnet)
            self.hosts += subnet
        if self.routed:
            self.router = Host(self, 'router', self._namespace('r'), '10.231.1.254')
            for s, switch in enumerate(self.switches):
                self._plug(self.router, f'eth{s + 1}', switch, 'router', f'10.231.{s + 1}.254/24', None)
            _in_ns(self.router.ns, 'sh', '-c', 'echo 1 > /proc/sys/net/ipv4/ip_forward')
        for host in self.hosts + ([self.router] if self.router else []):
            host._start_holder()

    def _plug(self, host, iface, switch, port, address, gateway):
        _ip('link', 'add', iface, 'netns', host.ns, 'type', 'veth', 'peer', 'name', port, 'netns', switch)
        _ip('-n', switch, 'link', 'set', port, 'master', 'br0', 'up')
        _ip('-n', host.ns, 'addr', 'add', address, 'dev', iface)
        _ip('-n', host.ns, 'link', 'set', iface, 'up')
        if gateway:
            _ip('-n', host.ns, 'route', 'add', 'default', 'via', gateway, 'dev', iface)
        host.links.append(Link(iface, switch, port, gateway))

    def close(self):
        """Stop every process started in the hosts (SIGTERM, then SIGKILL), then delete every namespace."""
        live = [p for p in self.processes if p.poll() is None]
        for proc in live:
            _signal_group(proc, signal.SIGTERM)
        deadline = time.monotonic() + STOP_GRACE
        for proc in live:
            try:
                proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        for proc in self.processes:
            stop(proc, signal.SIGKILL)
        for host in self.hosts + ([self.router] if self.router else []):
            if host._holder is not None:
                stop(host._holder, signal.SIGKILL)
        for ns in self._namespaces:
            _delete_namespace(ns)
        self._namespaces = []
        if self._saved_sigterm is not None:
            signal.signal(signal.SIGTERM, self._saved_sigterm)
            self._saved_sigterm = None
