"""Same command, same seed, same bytes: bags, the HTML page and the grid's tables, each made twice and compared.

Each artefact is made by two processes of its own, in two folders, with the
same command line (the rosbag2 metadata record names the bag's file, so the
name is the same). rclpy leaves CDR alignment gaps uninitialised, and they
differ from process to process: two processes are what shows them.
docs/bags.md says which fields of a bag cannot be fixed and why.
"""

import filecmp
import json
import subprocess
import sys

import pytest
from rosbags.highlevel import AnyReader

from mtd_interfaces.bag import read_bag, read_metadata
from mtd_interfaces.cdr import read_stamp_ns
from mtd_interfaces.topics import STEP_NS

STEPS, WARMUP = 40, 100


def run_args(seed=3):
    return ['--algorithm', 'sj', '--case', 'unknown', '--seed', str(seed), '--steps', str(STEPS), '--warmup', str(WARMUP)]


def mtd(*args, cwd, timeout=300):
    proc = subprocess.run([sys.executable, '-m', 'mtd_bringup.cli', *args], capture_output=True, text=True, cwd=cwd,
                          timeout=timeout)
    assert proc.returncode == 0, proc.stderr
    return proc


def same_bytes(a, b):
    return filecmp.cmp(a, b, shallow=False)


@pytest.fixture(scope='module')
def sim_bags(tmp_path_factory):
    """The same `mtd sim --bag run.mcap` in two folders, and once with another seed."""
    folders = [tmp_path_factory.mktemp(name) for name in ('first', 'second', 'other_seed')]
    for folder, seed in zip(folders, (3, 3, 4)):
        mtd('sim', *run_args(seed), '--bag', 'run.mcap', cwd=folder)
    return [folder / 'run.mcap' for folder in folders]


def test_two_sim_bags_of_one_command_are_byte_identical(sim_bags):
    first, second, other = sim_bags
    topics = {m.topic for m in read_bag(first, raw=True)}
    assert {'/mtd/markers', '/mtd/sensor_poses', '/mtd/obstacles', '/mtd/histogram'} <= topics   # the padded types
    assert same_bytes(first, second)
    assert not same_bytes(first, other)                  # the comparison can fail: another seed, other bytes


def test_the_identical_bags_still_read_in_rosbags_mcap_ros2_and_mtd_report(sim_bags, tmp_path):
    first = sim_bags[0]
    decoded = [(m.topic, m.log_time_ns) for m in read_bag(first)]               # mcap-ros2-support decodes each
    with AnyReader([first]) as reader:
        by_rosbags = [(conn.topic, stamp) for conn, stamp, raw in reader.messages()]
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
    assert by_rosbags == decoded and len(decoded) > 400
    report = json.loads(mtd('report', str(first), '--out', str(tmp_path / 'report'), '--json', cwd=tmp_path).stdout)
    assert report['matches_recorded'] is True and report['steps_recorded'] == STEPS


def test_two_report_pages_of_two_identical_runs_are_byte_identical(sim_bags, tmp_path):
    pages = []
    for bag, name in zip(sim_bags[:2], ('a', 'b')):
        out = tmp_path / name
        mtd('report', str(bag), '--out', str(out), '--html', cwd=tmp_path)
        pages.append(out)
    files = sorted(p.name for p in pages[0].iterdir())
    assert {'report.html', 'histogram.csv'} <= set(files) and files == sorted(p.name for p in pages[1].iterdir())
    for name in files:
        assert same_bytes(pages[0] / name, pages[1] / name), name


def test_two_grids_of_one_command_give_byte_identical_tables(tmp_path):
    """table2.csv and the other tables of `mtd experiments`, on two workers, so runs finish in either order.

    runs.jsonl is the grid's resume log, one line per run in the order runs finished: the same lines, in any order.
    """
    grid = ['experiments', '--out', 'out', '--configs', 'standard', '--cases', 'known', '--algorithms', 'parker',
            'random', '--runs', '3', '--steps', '40', '--warmup', '50', '--jobs', '2']
    outs = []
    for name in ('a', 'b'):
        (tmp_path / name).mkdir()
        mtd(*grid, cwd=tmp_path / name)
        outs.append(tmp_path / name / 'out')
    for name in ('table2.csv', 'table2.md', 'ranking.md', 'grid.json'):
        assert same_bytes(outs[0] / name, outs[1] / name), name
    lines = [sorted((out / 'runs.jsonl').read_text().splitlines()) for out in outs]
    assert lines[0] == lines[1] and len(lines[0]) == 6


def test_two_launch_bags_hold_the_same_messages_but_the_run_time_and_the_peers_place(tmp_path):
    """What `mtd launch --bag` cannot make identical, and nothing else.

    The end event carries `wall_s`, the run's measured wall time. The
    agents' peer messages reach the evaluator in the order DDS delivers
    them, and it records them as they come: a step's peers in any order,
    and a peer message of step t + 1 that overtakes the step record of t
    is logged at t (`RunRecorder.write_step`). Everything else, metadata
    included, is the same bytes in the same order.
    """
    bags = []
    for name in ('a', 'b'):
        (tmp_path / name).mkdir()
        mtd('launch', *run_args(), '--bag', 'run.mcap', '--json', cwd=tmp_path / name)
        bags.append(tmp_path / name / 'run.mcap')
    assert read_metadata(bags[0]) == read_metadata(bags[1])
    runs = []
    for bag in bags:
        messages, peers = [], []
        for m in read_bag(bag, raw=True):
            data = bytes(m.msg)
            if m.topic == '/mtd/peers':
                step = read_stamp_ns(data) // STEP_NS
                assert m.log_time_ns // STEP_NS in (step, step - 1)
                peers.append(data)
                continue
            if m.topic == '/mtd/events' and b'"event": "end"' in data:
                end = json.loads(data[8:-1])
                assert end.pop('wall_s') > 0
                data = json.dumps(end)
            messages.append((m.topic, m.log_time_ns, data))
        runs.append((messages, sorted(peers)))
    assert runs[0] == runs[1]
    assert len(runs[0][1]) == 5 * STEPS                   # sj: every agent sends every step
