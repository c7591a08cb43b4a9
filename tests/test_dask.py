"""`mtd experiments` on Dask: a real `dask scheduler` and two `dask worker` processes, one killed mid-sweep.

Whatever runs the runs (a cluster that loses a worker, the default LocalCluster, one process), every run's
stored result and the tables must be the same bytes; an interrupted sweep resumes without recomputing a run.
"""

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil
import pytest

from mtd_bringup import experiments
from mtd_bringup.errors import UsageError

DASK = str(Path(sys.executable).with_name('dask'))
GRID = ['--configs', 'standard', '--cases', 'known', '--algorithms', 'parker', 'krishna', '--runs', '2',
        '--steps', '100', '--warmup', '50', '--set', 'sensor_speed=3,4.5']
RUNS = 8


def mtd_command(out, *args):
    return [sys.executable, '-m', 'mtd_bringup.cli', 'experiments', '--out', str(out), *GRID, *args]


def mtd(out, *args):
    return subprocess.run(mtd_command(out, *args), capture_output=True, text=True, timeout=300)


def lines(out):
    path = out / 'runs.jsonl'
    return path.read_text().splitlines() if path.exists() else []


def run_keys(out):
    return [experiments._key(json.loads(line)) for line in lines(out)]


def task_key(row):
    """The Dask key mtd gave the run of `row` (a line of runs.jsonl of GRID)."""
    task = (*experiments._key(row), 1, 100, 50)
    return experiments.task_key(task, experiments.load_scenario(row['config']).text)


def wait_for(condition, seconds, what):
    deadline = time.monotonic() + seconds
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f'no {what} after {seconds} s')
        time.sleep(0.05)


def stop(proc):
    """SIGTERM `proc`'s whole session (a dask worker's nanny, its worker process, their resource tracker), then SIGKILL.

    The tracker ignores SIGTERM and unlinks the semaphores of the others once they are gone; SIGKILLed with them,
    it left 12 in /dev/shm.
    """
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            pass
        try:
            proc.wait(timeout=30)
            return
        except subprocess.TimeoutExpired:
            continue


def kill_worker(proc):
    """SIGKILL a `dask worker`'s nanny and worker process, as on a lost host; their tracker stays to unlink semaphores."""
    tracker = 'multiprocessing.resource_tracker'
    for victim in [psutil.Process(proc.pid), *psutil.Process(proc.pid).children(recursive=True)]:
        with contextlib.suppress(psutil.NoSuchProcess):
            if tracker not in ' '.join(victim.cmdline()):
                victim.kill()
    proc.wait(timeout=30)


@pytest.fixture(scope='module')
def reference(tmp_path_factory):
    """The sweep on one local worker: the bytes every other way of running it must reproduce."""
    out = tmp_path_factory.mktemp('one') / 'out'
    proc = mtd(out, '--jobs', '1')
    assert proc.returncode == 0, proc.stderr
    (out / 'stdout.txt').write_text(proc.stdout.replace(str(out), 'OUT'))
    return out


@pytest.fixture
def cluster(tmp_path):
    """A `dask scheduler` and two single-threaded `dask worker`s on 127.0.0.1: (address, workers)."""
    procs = []
    logs = tmp_path / 'logs'
    logs.mkdir()

    def start(name, *argv):
        with open(logs / name, 'w') as log:
            procs.append(subprocess.Popen([DASK, *argv], stdout=log, stderr=subprocess.STDOUT, cwd=tmp_path,
                                          start_new_session=True))
        return procs[-1]

    try:
        info = tmp_path / 'scheduler.json'
        start('scheduler', 'scheduler', '--host', '127.0.0.1', '--port', '0', '--no-dashboard',
              '--scheduler-file', str(info))
        wait_for(lambda: info.exists() and info.stat().st_size, 60, 'scheduler file')
        address = json.loads(info.read_text())['address']
        workers = [start(f'worker{i}', 'worker', address, '--nworkers', '1', '--nthreads', '1', '--no-dashboard',
                         '--local-directory', str(tmp_path / f'w{i}'), '--name', f'w{i}') for i in range(2)]
        from distributed import Client
        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=60)
            yield address, workers, client
    finally:
        for proc in reversed(procs):
            stop(proc)


def test_a_worker_killed_mid_sweep_loses_no_run_and_changes_no_digit(cluster, reference, tmp_path):
    address, workers, client = cluster
    out = tmp_path / 'cluster'
    proc = subprocess.Popen(mtd_command(out, '--scheduler', address), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        wait_for(lambda: lines(out) or proc.poll() is not None, 120, 'first run')
        assert proc.poll() is None and len(lines(out)) < RUNS, 'the sweep ended before a worker could be killed'
        # The victim: a worker still holding a stored run's result, if one does (then mtd did not let it go).
        names = {address: w['name'] for address, w in client.scheduler_info()['workers'].items()}
        holders = [names[address] for address, keys in client.has_what().items()
                   if any(str(key).startswith('mtd-run-') for key in keys)]
        kill_worker(workers[int((holders or ['w0'])[0][1:])])
        stored = lines(out)
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, stderr
    assert f'{RUNS} runs (0 already in {out}), 2 workers at {address}' in stderr
    keys = run_keys(out)
    assert len(keys) == RUNS and len(set(keys)) == RUNS
    # The killed worker was running a run (or the targets of some): the scheduler gave it to the other worker.
    # A run already stored is not among those it recomputed, though the killed worker had computed it.
    (removed,) = [msg for _, msg in client.get_events('all')
                  if isinstance(msg, dict) and msg.get('action') == 'remove-worker']
    assert any(str(key).startswith(('mtd-run-', 'mtd-track-')) for key in removed['processing-tasks']), removed
    assert not set(removed['lost-computed-tasks']) & {task_key(json.loads(line)) for line in stored}, removed
    assert sorted(lines(out)) == sorted(lines(reference))
    for name in ('table2.csv', 'table2.md', 'ranking.md'):
        assert (out / name).read_bytes() == (reference / name).read_bytes(), name
    assert stdout.replace(str(out), 'OUT') == (reference / 'stdout.txt').read_text()


def test_each_run_of_the_sweep_on_its_shared_target_track_is_the_run_alone(reference):
    """The sweep's runs of one seed and run index share one TargetTrack; each equals the run computed by itself."""
    rows = [json.loads(line) for line in lines(reference)]
    assert len(rows) == RUNS
    for row in rows:
        task = (*experiments._key(row), 1, 100, 50)
        alone = experiments.run_task(task, experiments.load_scenario(row['config']).text)
        assert json.dumps(alone) == json.dumps(row), row


def test_a_track_over_track_memory_is_not_made(monkeypatch):
    """Its runs get None for a track, and run_task then steps their own targets (as without a group)."""
    task = ('standard', '{}', 'unknown', 'parker', 0, 1, 100, 50)
    text = experiments.load_scenario('standard').text
    assert experiments.track_task(task, text) is not None
    monkeypatch.setattr(experiments, 'TRACK_MEMORY', 1000)
    assert experiments.track_task(task, text) is None


def test_the_default_local_cluster_writes_the_same_bytes(reference, tmp_path):
    out = tmp_path / 'default'
    proc = mtd(out)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.count('\n') <= 12 and 'Traceback' not in proc.stderr, proc.stderr
    assert sorted(lines(out)) == sorted(lines(reference))
    for name in ('table2.csv', 'table2.md', 'ranking.md'):
        assert (out / name).read_bytes() == (reference / name).read_bytes(), name


def ctrl_c_once(proc, ready, what, still_early):
    """Once `ready()`, Ctrl-C the whole process group of `proc` (an `mtd experiments`); the children it had then.

    `still_early()` is True, or why the moment has passed. The sweep must end with exit 130 and one line.
    """
    try:
        wait_for(lambda: ready() or proc.poll() is not None, 120, what)
        children = psutil.Process(proc.pid).children(recursive=True)
        early = still_early()
        assert proc.poll() is None and early is True, early
        os.killpg(proc.pid, signal.SIGINT)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            stop(proc)
    assert proc.returncode == 130, stderr
    assert stderr.rstrip().endswith('mtd experiments: interrupted') and 'Traceback' not in stderr, stderr
    return children


def test_an_interrupted_sweep_resumes_without_recomputing_a_run(reference, tmp_path):
    out = tmp_path / 'resume'
    proc = subprocess.Popen(mtd_command(out, '--jobs', '2'), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    children = ctrl_c_once(proc, lambda: len(lines(out)) >= 2, 'two runs',
                           lambda: len(lines(out)) < RUNS or 'the sweep ended before it could be interrupted')
    _, alive = psutil.wait_procs(children, timeout=15)           # the workers and the resource tracker go too
    assert len(children) >= 2 and not alive, alive
    first = lines(out)
    assert 2 <= len(first) < RUNS and not (out / 'table2.csv').exists()

    again = mtd(out, '--jobs', '1')
    assert again.returncode == 0, again.stderr
    assert f'{RUNS} runs ({len(first)} already in {out})' in again.stderr
    assert lines(out)[:len(first)] == first                      # the finished runs stand as they were
    keys = run_keys(out)
    assert len(keys) == RUNS and len(set(keys)) == RUNS          # and none ran twice
    assert sorted(lines(out)) == sorted(lines(reference))
    assert (out / 'table2.csv').read_bytes() == (reference / 'table2.csv').read_bytes()


def test_a_ctrl_c_while_the_cluster_starts_is_one_line_and_leaves_no_process(tmp_path):
    """Hit while the workers' forkserver imports Dask: it, a worker and Dask's exit hook each printed a traceback."""
    proc = subprocess.Popen(mtd_command(tmp_path / 'early', '--jobs', '2'), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    def forkserver():
        return [c for c in psutil.Process(proc.pid).children(recursive=True)
                if 'multiprocessing.forkserver' in ' '.join(c.cmdline())]
    children = ctrl_c_once(proc, forkserver, 'forkserver',
                           lambda: not lines(tmp_path / 'early') or 'the cluster had started before the Ctrl-C')
    _, alive = psutil.wait_procs(children, timeout=15)
    assert not alive, alive


def test_a_cluster_made_off_the_main_thread_needs_no_signal_handler():
    """Only the main thread may set one: a library caller's thread gets the cluster without the Ctrl-C deferral."""
    errors = []

    def make():
        try:
            with experiments.ctrl_c_deferred() as release:
                release()
        except Exception as exc:        # any error is the finding
            errors.append(exc)
    thread = threading.Thread(target=make)
    thread.start()
    thread.join()
    assert errors == []


def test_a_run_that_raises_is_reported_once_and_the_others_are_kept(tmp_path):
    import io

    from mtd_bringup.progress import Progress
    text = experiments.load_scenario('standard').text
    good = ('standard', '{}', 'known', 'parker', 0, 1, 20, 50)
    bad = ('standard', '{}', 'known', 'no_such_algorithm', 0, 1, 20, 50)
    done = {}
    with experiments.dask_client(jobs=1) as client, open(tmp_path / 'runs.jsonl', 'w') as log:
        failed = experiments.run_grid(client, [bad, good], {'standard': text}, log, done,
                                      Progress(2, stream=io.StringIO(), enabled=False))
    assert [task for task, _ in failed] == [bad]
    assert list(done) == [('standard', '{}', 'known', 'parker', 0)]
    assert len((tmp_path / 'runs.jsonl').read_text().splitlines()) == 1


@pytest.mark.parametrize('args, words', [
    (['--scheduler', '127.0.0.1:8786'], 'argument --scheduler: must be tcp://HOST:PORT'),
    (['--scheduler', 'tcp://127.0.0.1:0'], 'argument --scheduler: must be tcp://HOST:PORT'),
    (['--scheduler', 'tcp://127.0.0.1:8786', '--jobs', '2'], '--jobs sizes the local cluster'),
])
def test_a_bad_scheduler_address_is_one_line_and_exit_2(args, words, tmp_path):
    proc = mtd(tmp_path / 'out', *args)
    assert proc.returncode == 2 and proc.stderr.startswith(f'mtd experiments: error: {words}'), proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not (tmp_path / 'out').exists()


def test_a_scheduler_nobody_runs_is_one_line_within_the_timeout(tmp_path):
    import importlib
    import socket
    importlib.import_module('distributed')      # imported before the clock starts, as it is in mtd by then
    with socket.socket() as s:                     # a port that was free a moment ago: nothing listens there
        s.bind(('127.0.0.1', 0))
        port = s.getsockname()[1]
    address = f'tcp://127.0.0.1:{port}'
    proc = subprocess.Popen(mtd_command(tmp_path / 'out', '--scheduler', address), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    # The connect timed in this process, while mtd tries the same: a new process's start-up and imports are no
    # part of the timeout, and on shared cores they alone took 24 s (load average 38).
    start = time.monotonic()
    with pytest.raises(UsageError, match='cannot connect'):
        with experiments.dask_client(address):
            pass
    assert time.monotonic() - start < experiments.CONNECT_TIMEOUT + 5
    _, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 2 and 'cannot connect' in stderr, stderr
    assert f'after {experiments.CONNECT_TIMEOUT} s' in stderr, stderr         # what distributed says it waited
    assert len(stderr.strip().splitlines()) == 1 and not (tmp_path / 'out').exists()


BANDWIDTH = ['bandwidth', '--algorithms', 'parker', 'sj', '--rates', '0.025', '0.05', '--sensors', '3', '--runs', '2',
             '--steps', '60']


def test_mtd_bandwidth_on_the_cluster_writes_the_csv_one_local_worker_writes(cluster, tmp_path):
    address, _, client = cluster
    one = subprocess.run([sys.executable, '-m', 'mtd_bringup.cli', *BANDWIDTH, '--out', str(tmp_path / 'one'),
                          '--jobs', '1'], capture_output=True, text=True, timeout=300)
    def transitions():
        return sum(client.run(lambda dask_worker: dask_worker.state.transition_counter).values())
    before = transitions()
    on_cluster = subprocess.run([sys.executable, '-m', 'mtd_bringup.cli', *BANDWIDTH, '--out', str(tmp_path / 'dask'),
                                 '--scheduler', address], capture_output=True, text=True, timeout=300)
    assert one.returncode == 0 and on_cluster.returncode == 0, one.stderr + on_cluster.stderr
    assert f'on the Dask cluster at {address}' in on_cluster.stderr
    assert (tmp_path / 'one' / 'bandwidth.csv').read_bytes() == (tmp_path / 'dask' / 'bandwidth.csv').read_bytes()
    assert transitions() > before                  # the cluster's workers ran the runs


def test_mtd_bandwidth_with_jobs_and_a_scheduler_is_one_line_and_exit_2(tmp_path):
    proc = subprocess.run([sys.executable, '-m', 'mtd_bringup.cli', *BANDWIDTH, '--out', str(tmp_path / 'out'),
                           '--scheduler', 'tcp://127.0.0.1:8786', '--jobs', '2'], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2 and '--jobs sizes the local cluster' in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not (tmp_path / 'out').exists()
