"""Starting the mtd nodes as `ros2 run` would, and never leaving one behind.

Executables are resolved through the ament index exactly like `ros2 run
PKG EXE`: the package prefix from AMENT_PREFIX_PATH, then `<prefix>/lib/<PKG>/<EXE>`.
Each run takes its own ROS_DOMAIN_ID, leased with a lock file, and keeps
discovery on localhost, so concurrent runs and tests never hear each other;
a run split over hosts names its domain and how its nodes find each other
(`Discovery`) instead.
"""

import contextlib
import ctypes
import dataclasses
import fcntl
import ipaddress
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[3]
WORKSPACE_INSTALL = REPO / 'ros2_ws' / 'install'
DOMAIN_LOCKS = Path(tempfile.gettempdir()) / 'mtd-ros-domains'
DOMAIN_IDS = range(1, 102)


class LaunchError(Exception):
    """The graph could not be started or did not finish; one line for the user."""


def source_workspace(environ=None):
    """The environment `source ros2_ws/install/setup.bash` gives, without a shell.

    colcon describes each package's environment in `share/<pkg>/package.dsv`
    (`prepend-non-duplicate;VAR;value` lines, `source;file.dsv` includes);
    this applies them the way colcon's own setup scripts do. The Python
    prefix joins AMENT_PREFIX_PATH so the pip-installed ROS packages are found.
    """
    env = dict(os.environ if environ is None else environ)
    if WORKSPACE_INSTALL.is_dir():
        for prefix in sorted(p for p in WORKSPACE_INSTALL.iterdir() if (p / 'share' / p.name / 'package.dsv').is_file()):
            _apply_dsv(env, prefix, prefix / 'share' / prefix.name / 'package.dsv')
    _prepend(env, 'AMENT_PREFIX_PATH', sys.prefix, append=True)
    return env


def _apply_dsv(env, prefix, dsv):
    for line in dsv.read_text().splitlines():
        kind, _, rest = line.partition(';')
        if kind == 'source' and rest.endswith('.dsv'):
            _apply_dsv(env, prefix, (prefix / rest).resolve())
        elif kind in ('prepend-non-duplicate', 'append-non-duplicate'):
            var, _, value = rest.partition(';')
            value = str(prefix / value) if value and not os.path.isabs(value) else (value or str(prefix))
            _prepend(env, var, value, append=kind.startswith('append'))


def _prepend(env, var, value, append=False):
    parts = [p for p in env.get(var, '').split(os.pathsep) if p and p != value]
    env[var] = os.pathsep.join(parts + [value] if append else [value] + parts)


def resolve_executable(package, executable, prefix_path=None):
    """`ros2 run`'s lookup: get_package_prefix(package) / lib / package / executable."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    saved = os.environ.get('AMENT_PREFIX_PATH')
    os.environ['AMENT_PREFIX_PATH'] = prefix_path or source_workspace()['AMENT_PREFIX_PATH']
    try:
        prefix = get_package_prefix(package)
    except PackageNotFoundError:
        raise LaunchError(f'package {package} is not in the ament index; build the workspace with `make setup`') from None
    finally:
        if saved is None:
            os.environ.pop('AMENT_PREFIX_PATH', None)
        else:
            os.environ['AMENT_PREFIX_PATH'] = saved
    path = Path(prefix) / 'lib' / package / executable
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise LaunchError(f'no executable {executable} in package {package} ({path})')
    return path


class DomainLease:
    """Hold a ROS_DOMAIN_ID no other mtd run or test on this machine holds."""

    def __init__(self, preferred=None):
        self.preferred = preferred
        self.domain_id = None
        self._file = None

    def __enter__(self):
        DOMAIN_LOCKS.mkdir(parents=True, exist_ok=True)
        ids = list(DOMAIN_IDS)
        start = (self.preferred if self.preferred is not None else os.getpid()) % len(ids)
        for domain_id in ids[start:] + ids[:start]:
            f = open(DOMAIN_LOCKS / f'{domain_id}.lock', 'w')
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                f.close()
                continue
            self.domain_id, self._file = domain_id, f
            return self
        raise LaunchError(f'every ROS_DOMAIN_ID in {DOMAIN_IDS.start}..{DOMAIN_IDS.stop - 1} is in use by other mtd runs')

    def __exit__(self, *exc):
        if self._file is not None:
            fcntl.flock(self._file, fcntl.LOCK_UN)
            self._file.close()
            self._file = None


@dataclasses.dataclass(frozen=True)
class Discovery:
    """How a run's nodes find each other: 'localhost', 'subnet', or Fast DDS discovery servers.

    localhost keeps a run on this machine (the default: concurrent runs and
    tests never hear each other); subnet finds nodes on the local network by
    multicast; servers (HOST:PORT, ...) find them through discovery servers,
    across routers, where multicast does not go.
    """

    mode: str = 'localhost'
    servers: tuple = ()

    @classmethod
    def parse(cls, text):
        """'localhost', 'subnet' or 'server=HOST:PORT[,HOST:PORT]'; ValueError says what is wrong."""
        if text in ('localhost', 'subnet'):
            return cls(text)
        kind, _, rest = text.partition('=')
        if kind != 'server' or not rest:
            raise ValueError(f'{text!r}: expected localhost, subnet or server=HOST:PORT[,HOST:PORT]')
        servers = []
        for item in rest.split(','):
            host, _, port = item.rpartition(':')
            try:
                ipaddress.IPv4Address(host)
                if not 0 < int(port) < 65536:
                    raise ValueError
            except ValueError:
                raise ValueError(f'{item!r}: a discovery server is IPv4ADDRESS:PORT, e.g. 10.0.0.1:11811') from None
            servers.append(f'{host}:{int(port)}')
        return cls('server', tuple(servers))

    def env(self):
        """The variables that select this discovery (the others are removed)."""
        if self.mode == 'server':
            return {'ROS_DISCOVERY_SERVER': ';'.join(self.servers), 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}
        return {'ROS_AUTOMATIC_DISCOVERY_RANGE': self.mode.upper()}


def isolated_env(domain_id, base=None, discovery=None):
    """The environment of one run's processes: its domain, its discovery, the sourced workspace."""
    env = source_workspace(base)
    for var in ('ROS_LOCALHOST_ONLY', 'ROS_DISCOVERY_SERVER', 'ROS_STATIC_PEERS'):
        env.pop(var, None)
    env.update(ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED='1', **(discovery or Discovery()).env())
    return env


def ros_args(node_name, params):
    """`--ros-args` of one process; `node_name` None remaps no name (a process of several nodes names each)."""
    args = ['--ros-args'] + (['-r', f'__node:={node_name}'] if node_name else [])
    for key, value in params.items():
        if isinstance(value, (list, tuple)):
            value = '[' + ','.join(str(v) for v in value) + ']'
        elif isinstance(value, bool):
            value = 'true' if value else 'false'
        elif value == '':
            value = "''"
        args += ['-p', f'{key}:={value}']
    return args


def die_with_parent():
    """In a child, before exec: get SIGKILL when the parent dies, however it dies (a launcher killed with -9)."""
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


PR_SET_PDEATHSIG = 1


class ProcessGroup:
    """Child processes, each in its own session, stopped together however the run ends, the launcher's death included."""

    def __init__(self, env, log_dir):
        self.env = env
        self.log_dir = Path(log_dir)
        self.children = {}
        self.killed_any = False
        self.stopped = False

    def start(self, name, command):
        log = open(self.log_dir / f'{name}.log', 'wb')
        proc = subprocess.Popen(command, env=self.env, stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True, preexec_fn=die_with_parent)
        log.close()
        self.children[name] = proc
        return proc

    def log_tail(self, name, lines=5):
        try:
            text = (self.log_dir / f'{name}.log').read_text(errors='replace').strip().splitlines()
        except OSError:
            return ''
        return ' | '.join(text[-lines:])

    def alive(self):
        return {n: p for n, p in self.children.items() if p.poll() is None}

    def dump_stacks(self, names, stack_signal, timeout=2.0):
        """Have each live child of `names` that catches `stack_signal` write its threads' stacks to its log.

        For a node that outlived its run (`node_main.STACK_SIGNAL`): its log then
        says where it is stuck. Returns {name: True if its log took the stacks,
        False if it does not catch the signal}: a process before its handler or
        past Python's exit (native code) would die of it, so it is not sent.
        """
        sizes, answers = {}, {}
        for name in names:
            proc = self.children[name]
            if proc.poll() is not None:
                continue
            if not catches(proc.pid, stack_signal):
                answers[name] = False
                continue
            sizes[name] = self._log_size(name)
            proc.send_signal(stack_signal)
        if not sizes:
            return answers
        deadline, last, still_since = time.monotonic() + timeout, None, time.monotonic()
        while time.monotonic() < deadline:      # until every log has grown and then stayed put for 0.2 s
            now = {name: self._log_size(name) for name in sizes}
            if now != last:
                last, still_since = now, time.monotonic()
            elif all(now[name] != sizes[name] for name in sizes) and time.monotonic() - still_since > 0.2:
                break
            time.sleep(0.05)
        answers.update({name: self._log_size(name) != size for name, size in sizes.items()})
        return answers

    def _log_size(self, name):
        try:
            return (self.log_dir / f'{name}.log').stat().st_size
        except OSError:
            return -1

    def wait(self, names, timeout):
        deadline = time.monotonic() + timeout
        for name in names:
            proc = self.children[name]
            try:
                proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                return False
        return True

    def stop(self, grace=5.0):
        """SIGINT every live child (rclpy shuts down cleanly on it), SIGKILL what is left; once."""
        if self.stopped:
            return
        self.stopped = True
        for proc in self.alive().values():
            _signal_group(proc, signal.SIGINT)
        deadline = time.monotonic() + grace
        for proc in self.children.values():
            try:
                proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                _signal_group(proc, signal.SIGKILL)
                proc.wait()
                self.killed_any = True
        for proc in self.children.values():
            _signal_group(proc, signal.SIGKILL)
        ended = time.time()
        # A child killed by a signal (by us, by a test, by the OOM killer) leaves its Fast DDS
        # shared-memory ports behind, and later participants on them lose samples.
        if self.killed_any or any(p.returncode is not None and p.returncode < 0 for p in self.children.values()):
            clean_shared_memory(self.env)
        elif self.env.get('ROS_DOMAIN_ID', '').isdigit():
            remove_unused_domain_ports(int(self.env['ROS_DOMAIN_ID']), ended)


def catches(pid, sig):
    """Whether process `pid` has a handler for signal `sig` (the SigCgt mask of /proc/PID/status)."""
    try:
        status = Path(f'/proc/{pid}/status').read_text()
    except OSError:
        return False
    caught = next((line.split()[1] for line in status.splitlines() if line.startswith('SigCgt:')), '0')
    return bool(int(caught, 16) >> (sig - 1) & 1)


def _signal_group(proc, sig):
    try:
        os.killpg(proc.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def clean_shared_memory(env, settle=5.0):
    """Remove what killed Fast DDS participants left in /dev/shm (`remove_dead_shm`), the run's domain's ports too.

    A participant that talked to the run's nodes (a viewer) still maps their ports for a moment after they
    are gone; while a dead port is kept for that, the sweep is repeated, for `settle` seconds at most.
    """
    domain = env.get('ROS_DOMAIN_ID', '')
    deadline = time.monotonic() + settle
    while remove_dead_shm(int(domain) if domain.isdigit() else None) and time.monotonic() < deadline:
        time.sleep(0.5)


SHM = Path('/dev/shm')
#: Fast DDS's ports: 7400 + 250 * domain, then the domain's participants' (its shared-memory ports are the same numbers).
PORT_BASE, PORT_DOMAIN_GAIN = 7400, 250
#: The files of one Fast DDS object: a port (its ring buffer, lock file and named mutex) or a segment and its lock file.
_SHM_FILE = re.compile(r'(?:sem\.)?fastrtps_(port\d+|[0-9a-f]{16})(?:_el|_sl|_mutex)?')


def remove_dead_shm(domain_id=None):
    """Remove the Fast DDS files in /dev/shm that no live participant uses any more.

    Each participant has segments and ports (a 52 KB ring buffer each: one in
    its domain's range, one numbered from 7000 that no domain owns), each with
    a lock file (_el, _sl when shared) that its owner holds locked while it
    lives. One killed with SIGKILL leaves its own behind, unlocked; and since a
    port goes only when the last process that opened it closes it, every port
    it sent to outlives its listener with no lock file at all, which `fastdds
    shm clean` (it looks for lock files) never finds: a killed run would leave
    10 to 30 files. Dead here: an object whose lock file no process holds
    (Fast DDS's own test, and shm clean's); a port without one that no live
    process maps, or in `domain_id`'s range (a run that has ended) even one
    that a live process maps (a viewer that talked to the run's nodes).
    Returns how many dead ports it kept because a live process maps them.
    """
    low = None if domain_id is None else PORT_BASE + PORT_DOMAIN_GAIN * domain_id
    objects = _fast_dds_objects()
    mapped, kept = None, 0
    for key, files in objects.items():
        if any(name.endswith(('_el', '_sl')) for name in files):
            if shm_in_use(key):
                continue
        elif not key.startswith('port'):
            continue        # a segment without its lock file: being made, or not Fast DDS's to judge here
        elif low is None or not low <= int(key[4:]) < low + PORT_DOMAIN_GAIN:
            mapped = mapped_shm() if mapped is None else mapped
            if any(name in mapped for name in files):
                kept += 1   # outside the run's range, a sender may have opened it before its listener came
                continue
        for name in files:
            with contextlib.suppress(OSError):
                (SHM / name).unlink()
    return kept


def remove_unused_domain_ports(domain_id, ended, settle=0.1):
    """After a whole run: remove the lock-less ports of its domain's range that no live process uses.

    Fast DDS removes a port when the last process that opened it closes it, yet one whole run in the
    200 launches of a loaded soak (2026-12-20) left one of its domain's. Unlike `remove_dead_shm`, this
    touches no lock file, no port outside the domain's range, none that a live process maps or holds
    open and none whose inode changed after the run `ended` (a `time.time()`; `settle` covers the
    kernel's coarse file clock), so another participant making its ports, in any domain, is never in
    its way. Returns the ports removed.
    """
    low = PORT_BASE + PORT_DOMAIN_GAIN * domain_id
    unused = {key: files for key, files in _fast_dds_objects().items()
              if key.startswith('port') and low <= int(key[4:]) < low + PORT_DOMAIN_GAIN
              and not any(n.endswith(('_el', '_sl')) for n in files)}
    if not unused:
        return []
    held = mapped_shm()
    removed = []
    for key, files in sorted(unused.items()):
        if any(name in held or _changed_since(name, ended - settle) for name in files):
            continue
        for name in files:
            with contextlib.suppress(OSError):
                (SHM / name).unlink()
        removed.append(key)
    return removed


def _fast_dds_objects():
    """{object key ('port7411', or a segment's 16 hex digits): its files in /dev/shm}."""
    try:
        names = os.listdir(SHM)
    except OSError:
        return {}
    objects = {}
    for name in names:
        match = _SHM_FILE.fullmatch(name)
        if match:
            objects.setdefault(match.group(1), []).append(name)
    return objects


def _changed_since(name, since):
    try:
        return (SHM / name).stat().st_ctime >= since
    except OSError:
        return True


def shm_in_use(key):
    """Whether a live process holds the lock file of Fast DDS object `key` ('port7411', or a segment's 16 hex digits)."""
    for suffix in ('_el', '_sl'):
        try:
            with open(SHM / f'fastrtps_{key}{suffix}', 'rb') as f:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        except OSError:
            continue
    return False


def mapped_shm(pids=None):
    """The /dev/shm names the processes `pids` (any this user may read: None) map or hold open.

    Matched by device and inode, not by name: a process in another mount namespace (a host of the
    multi-host tests, a test's private /dev/shm) maps files of the same names that are not these.
    """
    files = {}
    with contextlib.suppress(OSError):
        for entry in os.scandir(SHM):
            with contextlib.suppress(OSError):
                st = entry.stat(follow_symlinks=False)
                files[st.st_dev, st.st_ino] = entry.name
    held = set()
    for pid in pids if pids is not None else (p for p in os.listdir('/proc') if p.isdigit()):
        with contextlib.suppress(OSError):
            for line in Path(f'/proc/{pid}/maps').read_text().splitlines():
                fields = line.split(maxsplit=5)
                if len(fields) == 6 and fields[5].startswith('/dev/shm/'):
                    major, minor = fields[3].split(':')
                    name = files.get((os.makedev(int(major, 16), int(minor, 16)), int(fields[4])))
                    if name is not None:
                        held.add(name)
        with contextlib.suppress(OSError):
            for fd in os.listdir(f'/proc/{pid}/fd'):
                with contextlib.suppress(OSError):
                    if os.readlink(f'/proc/{pid}/fd/{fd}').startswith('/dev/shm/'):
                        st = os.stat(f'/proc/{pid}/fd/{fd}')
                        name = files.get((st.st_dev, st.st_ino))
                        if name is not None:
                            held.add(name)
    return held
