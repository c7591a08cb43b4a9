"""What the Foxglove live view costs the distributed lockstep: launches without and with --foxglove, in turns.

    .venv/bin/python benchmarks/foxglove_speed.py [--rounds 3] [--steps 1000] [--algorithm sj] [--case unknown]
                                                  [--agents-per-process 1] [--warmup 600]

Each round runs one launch of each kind in turn, because single launches on a shared 2-core machine
spread by about 10 %: without --foxglove; with it and a WebSocket client subscribed to what the shipped
layout (docs/foxglove-layout.json) shows (markers, obstacles, histogram); with it and a client subscribed
to every channel. Each run is one `launch_run` of the standard scenario (seed 1, 600 warm-up steps) in a
process of its own; its rate is the measured steps over the end event's `wall_s` (the lockstep alone).
The client connects as the bridge starts and stays to the end; the table says how many messages it got.
With --idle-client the client's thread runs under SCHED_IDLE, as the bridge does: the run's own
processes then come first on a shared core, and what is left is what serving costs the lockstep,
not what a viewer on the same core costs. The CPU column is the CPU time of all the run's processes
(world, agents, evaluator and, with --foxglove, the bridge; not the client), which a busy neighbour
inflates far less than the wall time.
"""

import argparse
import asyncio
import json
import os
import socket
import subprocess
import sys
import threading
import time

import websockets

ONE_RUN = '''
import json, resource, sys
from mtd_bringup.launch import launch_run
from mtd_core.scenario import load_scenario, resolve_path
algorithm, case = sys.argv[1], sys.argv[2]
steps, port, k, warmup = (int(a) for a in sys.argv[3:7])
scenario = load_scenario('standard')
summary = launch_run(scenario, str(resolve_path('standard').resolve()), case, algorithm, 1, 0, steps, warmup, None,
                     foxglove=('127.0.0.1', port) if port else None, agents_per_process=k)
end = next(e for e in summary['events'] if e['event'] == 'end')
used = resource.getrusage(resource.RUSAGE_CHILDREN)
print(json.dumps({'rate': steps / end['wall_s'], 'cpu_s': used.ru_utime + used.ru_stime,
                  'complete': summary['complete'], 'dead': summary['dead']}))
'''


def free_port():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


#: What each kind of run's client subscribes to (None: no --foxglove).
KINDS = {'without': None, 'layout': ('/mtd/markers', '/mtd/obstacles', '/mtd/histogram'), 'all': ()}


async def watch(port, wanted, counted, idle, within=1800.0):
    """Connect as soon as the bridge listens, subscribe to `wanted` (empty: all), count messages until it closes."""
    if idle:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))     # this thread only
    deadline = time.monotonic() + within
    while True:
        try:
            ws = await websockets.connect(f'ws://127.0.0.1:{port}', subprotocols=['foxglove.sdk.v1'], max_size=None)
            break
        except OSError:
            if time.monotonic() > deadline:
                return
            await asyncio.sleep(0.1)
    channels = []
    async for frame in ws:
        if isinstance(frame, str):
            op = json.loads(frame)
            if op['op'] == 'advertise':
                channels += [c['id'] for c in op['channels'] if not wanted or c['topic'] in wanted]
                await ws.send(json.dumps({'op': 'subscribe',
                                          'subscriptions': [{'id': c, 'channelId': c} for c in channels]}))
        else:
            counted[0] += 1


def one_run(algorithm, case, steps, wanted, idle=False, agents_per_process=1, warmup=600):
    """(steps/s, CPU s of the run's processes, messages the client got or None); `wanted` None: no --foxglove."""
    live = wanted is not None
    port = free_port() if live else 0
    counted = [0]
    client = threading.Thread(target=lambda: asyncio.run(watch(port, wanted, counted, idle)), daemon=True)
    if live:
        client.start()
    out = subprocess.run([sys.executable, '-c', ONE_RUN, algorithm, case, str(steps), str(port),
                          str(agents_per_process), str(warmup)], check=True,
                         capture_output=True, text=True, timeout=1800).stdout
    result = json.loads(out.strip().splitlines()[-1])
    if not result['complete'] or result['dead']:
        raise SystemExit(f'a run was not whole: {result}')
    if live:
        client.join(30)
    return result['rate'], result['cpu_s'], counted[0] if live else None


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rounds', type=int, default=3)
    parser.add_argument('--steps', type=int, default=1000)
    parser.add_argument('--algorithm', default='sj')
    parser.add_argument('--case', default='unknown')
    parser.add_argument('--idle-client', action='store_true', help="run the client's thread under SCHED_IDLE")
    parser.add_argument('--agents-per-process', type=int, default=1, metavar='K', help='K agents to a process')
    parser.add_argument('--warmup', type=int, default=600)
    args = parser.parse_args()
    rates, cpus, received = ({kind: [] for kind in KINDS} for _ in range(3))
    for _ in range(args.rounds):
        for kind, wanted in KINDS.items():
            rate, cpu, messages = one_run(args.algorithm, args.case, args.steps, wanted, args.idle_client,
                                          args.agents_per_process, args.warmup)
            rates[kind].append(rate)
            cpus[kind].append(cpu)
            received[kind].append(messages)
            print(f'{kind}: {rate:.1f} steps/s, {cpu:.1f} CPU s' +
                  ('' if messages is None else f', {messages} messages served'), flush=True)

    def mean(values):
        return sum(values) / len(values)
    client = ', client SCHED_IDLE' if args.idle_client else ''
    print(f'\n{args.algorithm}, {args.case}, {args.steps} steps, {args.rounds} rounds{client}\n'
          '| | steps/s | mean | / without | CPU s of the run (mean) | / without | messages the client got |\n'
          '|---|---|---|---|---|---|---|')
    for kind in KINDS:
        got = '' if kind == 'without' else f'{min(received[kind])} to {max(received[kind])}'
        print(f'| {kind} | {", ".join(f"{r:.1f}" for r in rates[kind])} | {mean(rates[kind]):.1f} | '
              f'{mean(rates[kind]) / mean(rates["without"]):.2f} | {mean(cpus[kind]):.1f} | '
              f'{mean(cpus[kind]) / mean(cpus["without"]):.2f} | {got} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
