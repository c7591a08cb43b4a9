"""How long a participant that is already in the domain takes to find one that comes after it, on localhost.

    .venv/bin/python benchmarks/discovery.py [--trials 10]

Per trial, in a fresh leased domain with mtd's localhost discovery: a watcher
starts and waits; one second later a newcomer starts; the figure is the time
from the newcomer's first line (its node is up) to the watcher seeing its node
name. Once with Fast DDS's defaults (no profile file) and once with
mtd_interfaces/fastdds_lockstep.xml, the profile every mtd node loads. A run's
world, evaluator and agents start within a second of each other, and a live
view or a `mtd replay` joins a run that is already there.
"""

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

WATCHER = '''
import time, rclpy
rclpy.init()
node = rclpy.create_node('watcher')
print('ready', flush=True)
while len(node.get_node_names()) < 2:
    rclpy.spin_once(node, timeout_sec=0.01)
print(time.monotonic(), flush=True)
'''
NEWCOMER = '''
import time, rclpy
rclpy.init()
node = rclpy.create_node('newcomer')
print(time.monotonic(), flush=True)
time.sleep(30)
'''


def found_after(env, limit=10.0):
    """Seconds from the newcomer's start to the watcher seeing it (None: not within `limit`)."""
    watcher = subprocess.Popen([sys.executable, '-c', WATCHER], env=env, stdout=subprocess.PIPE, text=True)
    newcomer = None
    try:
        watcher.stdout.readline()
        time.sleep(1.0)
        newcomer = subprocess.Popen([sys.executable, '-c', NEWCOMER], env=env, stdout=subprocess.PIPE, text=True)
        up = float(newcomer.stdout.readline())
        try:
            seen = float(watcher.communicate(timeout=limit)[0].split()[-1])
        except subprocess.TimeoutExpired:
            return None
        return max(0.0, seen - up)
    finally:
        for proc in (watcher, newcomer):
            if proc is not None:
                proc.kill()
                proc.wait()


def main():
    from mtd_bringup.processes import DomainLease, isolated_env
    from mtd_interfaces.node_main import FASTDDS_PROFILE

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--trials', type=int, default=10)
    args = parser.parse_args()
    defaults = Path(tempfile.mkdtemp()) / 'fastdds_defaults.xml'
    defaults.write_text('<?xml version="1.0" encoding="UTF-8" ?>\n'      # a profile that sets nothing
                        '<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"><profiles>'
                        '<participant profile_name="unused"><rtps/></participant></profiles></dds>\n')
    print(f'{args.trials} trials each: seconds from a newcomer starting to an earlier participant seeing it')
    print('| profile | median | max | over 1 s | not within 10 s |')
    print('|---|---|---|---|---|')
    for label, profile in (("Fast DDS's defaults", defaults), ('fastdds_lockstep.xml', FASTDDS_PROFILE)):
        times = []
        for _ in range(args.trials):
            with DomainLease() as lease:
                env = dict(isolated_env(lease.domain_id), FASTRTPS_DEFAULT_PROFILES_FILE=str(profile),
                           FASTDDS_DEFAULT_PROFILES_FILE=str(profile))
                times.append(found_after(env))
            print('.', end='', file=sys.stderr, flush=True)
        seen = [t for t in times if t is not None]
        print(f'| {label} | {statistics.median(seen) if seen else float("nan"):.2f} | '
              f'{max(seen) if seen else float("nan"):.2f} | {sum(t > 1.0 for t in seen)} | '
              f'{times.count(None)} |', flush=True)
    print(file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
