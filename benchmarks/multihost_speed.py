"""Steps/s of one run split over three hosts (network namespaces), beside the same run on one host, and under loss.

    sudo .venv/bin/python benchmarks/multihost_speed.py [--steps 600] [--algorithm sj] [--losses 0 0.01 0.1]
                                                        [--agents-per-process 1]

Host A runs the world and the evaluator, B agents 0-2, C agents 3-4, on one subnet (SUBNET discovery),
each host with its own /dev/shm, so everything between hosts goes over UDP. Loss is dropped packets each
way on every host's link (tc clsact + BPF, tests/netns.py). The rate is the world's own: measured steps
over the wall time of the lockstep (the end event's wall_s; start-up and warm-up are not in it).
`--no-profile` adds the 10 % case with Fast DDS's default heartbeat (3 s) instead of mtd's (100 ms).

    sudo .venv/bin/python benchmarks/multihost_speed.py --against OTHER.xml [--pairs 3] [--loss 0.1]

instead runs alternating pairs of the 3-host lossy case: mtd's Fast DDS profile, and OTHER.xml.
"""

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'tests'))

import netns  # noqa: E402

from mtd_interfaces import auth  # noqa: E402

DOMAIN = 211


def launch(host, nodes, key, discovery, args, env_extra=None, json_out=False):
    argv = [sys.executable, '-m', 'mtd_bringup.cli', 'launch', '--algorithm', args.algorithm, '--case', args.case,
            '--steps', str(args.steps), '--warmup', '30', '--seed', '4', '--nodes', nodes, '--run-key-file', str(key),
            '--domain-id', str(DOMAIN), '--discovery', discovery, '--no-bag', '--accept-degraded',
            '--agents-per-process', str(args.agents_per_process)]
    env = {**netns.dds_env(DOMAIN), **(env_extra or {})}
    return host.popen(argv + (['--json'] if json_out else []), env=env, stdout=subprocess.PIPE,
                      stderr=subprocess.PIPE, text=True)


def run(args, key, hosts, loss, env_extra=None):
    with netns.Network(hosts) as net:
        for host in net.hosts:
            host.loss(loss)
        if hosts == 1:
            procs = [launch(net.hosts[0], 'world,evaluator,agent:0-4', key, 'localhost', args, env_extra, True)]
        else:
            a, b, c = net.hosts
            procs = [launch(a, 'world,evaluator', key, 'subnet', args, env_extra, True),
                     launch(b, 'agent:0-2', key, 'subnet', args, env_extra),
                     launch(c, 'agent:3-4', key, 'subnet', args, env_extra)]
        outs = [p.communicate(timeout=1800) for p in procs]
    result = json.loads(outs[0][0])
    return args.steps / result['wall_s'][0], result['dead'][0], result['k']


def pairs(args):
    """Alternating 3-host runs at `args.loss`: mtd's profile and `args.against`, in turn first."""
    other = {'FASTRTPS_DEFAULT_PROFILES_FILE': str(args.against.resolve()),
             'FASTDDS_DEFAULT_PROFILES_FILE': str(args.against.resolve())}
    with tempfile.TemporaryDirectory() as tmp:
        key = auth.write_key_file(Path(tmp) / 'run.key')
        print(f'{args.algorithm}/{args.case}, standard scenario, {args.steps} measured steps, 3 hosts, '
              f'{args.loss:.0%} loss')
        print('| pair | profile | steps/s | dead | k |')
        print('|---|---|---|---|---|')
        for i in range(args.pairs):
            order = [('fastdds_lockstep.xml', None), (args.against.name, other)]
            for label, env_extra in (order if i % 2 == 0 else order[::-1]):
                rate, dead, k = run(args, key, 3, args.loss, env_extra)
                print(f'| {i} | {label} | {rate:.2f} | {dead} | {k} |', flush=True)
    return 0


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--steps', type=int, default=600)
    parser.add_argument('--algorithm', default='sj')
    parser.add_argument('--case', default='unknown')
    parser.add_argument('--no-profile', action='store_true', help="also run 10 %% loss with Fast DDS's defaults")
    parser.add_argument('--against', type=Path, help='a Fast DDS profile to compare with in alternating pairs')
    parser.add_argument('--pairs', type=int, default=3)
    parser.add_argument('--loss', type=float, default=0.1)
    parser.add_argument('--losses', type=float, nargs='+', default=[0.0, 0.01, 0.1],
                        help='the 3-host cases: loss each way on every link')
    parser.add_argument('--agents-per-process', type=int, default=1, metavar='K',
                        help='K agents to a process (each host groups only its own agents)')
    args = parser.parse_args()
    netns.sweep_stale()
    if args.against is not None:
        return pairs(args)
    cases = [('one host', 1, 0.0, None)]
    cases += [(f'3 hosts, {loss:.0%} loss' if loss else '3 hosts', 3, loss, None) for loss in args.losses]
    if args.no_profile:
        empty = Path(tempfile.mkdtemp()) / 'fastdds_defaults.xml'
        empty.write_text('<?xml version="1.0" encoding="UTF-8" ?>\n'
                         '<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"><profiles/></dds>\n')
        cases.append(('3 hosts, 10 % loss, Fast DDS default heartbeat', 3, 0.1,
                      {'FASTRTPS_DEFAULT_PROFILES_FILE': str(empty)}))
    with tempfile.TemporaryDirectory() as tmp:
        key = auth.write_key_file(Path(tmp) / 'run.key')
        print(f'{args.algorithm}/{args.case}, standard scenario, {args.steps} measured steps')
        print(f'| {"set-up":<48} | steps/s | x one host | dead | k equals one host |')
        print(f'|{"-" * 50}|---------|------------|------|-------------------|')
        base = None
        for label, hosts, loss, env_extra in cases:
            rate, dead, k = run(args, key, hosts, loss, env_extra)
            base = base or (rate, k)
            print(f'| {label:<48} | {rate:7.1f} | {rate / base[0]:10.2f} | {str(dead):<4} | '
                  f'{"yes" if k == base[1] else "NO":<17} |', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
