"""A hostile participant in a live run's ROS domain, and the table of what it changed.

`python benchmarks/attack.py` launches the standard case twice with the same
seed, once alone and once with this script's stranger in its domain, and
prints, per attack, what the stranger sent and what the run made of it; the
result of the attacked run must equal the clean one number for number.

`python benchmarks/attack.py --stranger --sensors 5 [ATTACK ...]` is the
stranger itself (the test and the table start it in the run's domain).
It knows everything but the run key: it forges commands for every sensor,
histograms for every step, peer messages, an `end` and a timeout event, floods one
topic with 10,000 messages, takes an agent's node name, and replays what
it heard earlier in the same run.
"""

import argparse
import collections
import json
import os
import selectors
import subprocess
import sys
import time

ATTACKS = ('commands', 'histograms', 'peers', 'events', 'flood', 'replay', 'fake-seals')
FLOOD = 10_000
FLOOD_SLICE = 1000
RUNS = (('sj', 'unknown'), ('krishna', 'known'), ('parker', 'unknown'))


def stranger(n_sensors, attacks, flood_topic, seconds):
    import numpy as np
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import PointCloud2
    from std_msgs.msg import String, UInt32MultiArray

    from mtd_core.packets import PeerMessage
    from mtd_interfaces import convert, topics
    from mtd_interfaces.node_main import use_lockstep_profile

    use_lockstep_profile()                    # the nodes' profile: fast repair, found at once
    rclpy.init()
    node = Node('mtd_agent_2')          # an agent's node name, taken
    qos = topics.LOCKSTEP
    cmd_pubs = [node.create_publisher(TwistStamped, topics.command_topic(i), qos) for i in range(n_sensors)]
    obs_pubs = [node.create_publisher(PointCloud2, topics.observation_topic(i), qos) for i in range(n_sensors)]
    pubs = {topics.HISTOGRAM: node.create_publisher(UInt32MultiArray, topics.HISTOGRAM, qos),
            topics.EVENTS: node.create_publisher(String, topics.EVENTS, qos),
            topics.PEERS: node.create_publisher(PointCloud2, topics.PEERS, qos),
            topics.TARGETS: node.create_publisher(PointCloud2, topics.TARGETS, qos)}
    pubs.update({topics.command_topic(i): p for i, p in enumerate(cmd_pubs)})
    pubs.update({topics.observation_topic(i): p for i, p in enumerate(obs_pubs)})
    sent = collections.Counter()
    heard = collections.deque()
    state = {'step': None, 'events_sent': False, 'flood': None, 'flooded': 0}

    def fake_seal(data, sender):
        """A seal of the right shape whose tag is not the run key's."""
        return bytes(data).replace(b'map\0', b'map#' + sender.encode() + b'#' + os.urandom(16).hex().encode() + b'\0', 1)

    own = set()

    def send(topic, data):
        """Publish, and remember it as ours, so the replay repeats only what the run's own nodes sent."""
        if len(own) < 1_000_000:
            own.add(hash(bytes(data)))
        pubs[topic].publish(data)
        sent[topic] += 1

    def on_observation(data):
        try:
            step = convert.decode_observation(bytes(data))[0]
        except convert.MessageError:
            return
        if state['step'] is not None and step <= state['step']:
            return                              # an old one (its own replays among them)
        state['step'] = step
        if 'commands' in attacks:
            for i in range(n_sensors):
                for t in (step, step + 1):
                    send(topics.command_topic(i), convert.command_msg(t, i, (25.0, -25.0)))
        if 'histograms' in attacks:
            send(topics.HISTOGRAM, serialize_message(convert.histogram_msg(step, [0] * (n_sensors + 1))))
        if 'peers' in attacks:
            for i in range(n_sensors):
                message = PeerMessage(sensor_id=i, step=step, position=(1.0, 1.0), goal=(2.0, 2.0))
                cloud = convert.peer_cloud(message)
                send(topics.PEERS, fake_seal(cloud, f'sensor_{i}') if 'fake-seals' in attacks else cloud)
        if 'fake-seals' in attacks:
            for i in range(n_sensors):
                send(topics.command_topic(i), convert.command_msg(step, i, (0.0, 0.0)).replace(
                    f'sensor_{i}\0'.encode(), f'sensor_{i}#sensor_{i}#{os.urandom(16).hex()}##\0'.encode()))
            targets = convert.targets_cloud(step, np.zeros((0, 5)))
            send(topics.TARGETS, fake_seal(targets, 'world'))
        if 'events' in attacks and step >= 25 and not state['events_sent']:
            state['events_sent'] = True
            send(topics.EVENTS, serialize_message(convert.event_msg('timeout', sensor=1, step=step, reason='forged')))
            send(topics.EVENTS, serialize_message(convert.event_msg('end', steps=step, dead=[0, 1, 2, 3, 4])))
            send(topics.EVENTS, serialize_message(String(data=json.dumps({'event': 'end', 'seal': 'world#' + '0' * 32}))))
        if 'flood' in attacks and step >= 40 and state['flood'] is None:
            state['flood'] = convert.command_msg(step, 1, (9.0, 9.0))
            own.add(hash(state['flood']))

    def remember(topic):
        def on_raw(data):
            data = bytes(data)
            if 'replay' in attacks and hash(data) not in own:
                own.add(hash(data))
                heard.append((state['step'] if state['step'] is not None else -1, topic, data))
        return on_raw

    # It keeps only the newest of what it hears: a stranger that fell behind the run on a busy machine
    # forged and replayed for steps long gone, after the nodes it attacked had stopped counting.
    newest = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE)
    recent = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)
    subs = [node.create_subscription(PointCloud2, topics.observation_topic(i), remember(topics.observation_topic(i)),
                                     recent, raw=True) for i in range(n_sensors)]
    subs.append(node.create_subscription(PointCloud2, topics.observation_topic(0), on_observation, newest, raw=True))
    for topic, msg_type in [(topics.PEERS, PointCloud2), (topics.TARGETS, PointCloud2), (topics.HISTOGRAM, UInt32MultiArray),
                            *((topics.command_topic(i), TwistStamped) for i in range(n_sensors))]:
        subs.append(node.create_subscription(msg_type, topic, remember(topic), recent, raw=True))
    executor = SingleThreadedExecutor()      # one, kept: rclpy.spin_once re-adds the node and rebuilds the wait
    executor.add_node(node)                  # set each call, which left the stranger behind the run
    deadline = time.monotonic() + seconds
    print('ready', flush=True)
    try:
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
            while heard and state['step'] is not None and state['step'] >= heard[0][0] + 2:
                _, topic, data = heard.popleft()           # two steps on: what it heard is decided by then
                send(topic, data)
            if state['flood'] is not None and state['flooded'] < FLOOD:
                for _ in range(FLOOD_SLICE):            # in slices, so that the replays go on meanwhile
                    pubs[flood_topic].publish(state['flood'])
                sent[flood_topic] += FLOOD_SLICE
                state['flooded'] += FLOOD_SLICE
    except KeyboardInterrupt:
        pass
    finally:
        print(json.dumps(dict(sent)), flush=True)
        node.destroy_node()
        rclpy.try_shutdown()


def start_stranger(domain_id, n_sensors=5, attacks=(), seconds=600.0, ready_timeout=120.0):
    """The stranger in `domain_id`, once it is listening: started with the run, it was late on a busy machine.

    Its stdout's last line, once it is sent SIGINT, is what it sent per topic (JSON).
    """
    from mtd_bringup.processes import isolated_env

    proc = subprocess.Popen([sys.executable, __file__, '--stranger', '--sensors', str(n_sensors), '--seconds',
                             str(seconds), *attacks], env=isolated_env(domain_id), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    if not selectors_ready(proc.stdout, ready_timeout) or proc.stdout.readline().strip() != 'ready':
        proc.kill()
        raise RuntimeError(f'the stranger did not start: {proc.communicate()[1].strip()[-500:]}')
    return proc


def selectors_ready(stream, timeout):
    """Whether `stream` has something to read within `timeout` seconds."""
    with selectors.DefaultSelector() as selector:
        selector.register(stream, selectors.EVENT_READ)
        return bool(selector.select(timeout))


def lockstep_rate(summary, steps):
    """Measured steps over the end event's `wall_s` (0.0 when the run has no end event)."""
    end = next((e for e in summary['events'] if e.get('event') == 'end'), None)
    return steps / end['wall_s'] if end and end.get('wall_s') else 0.0


def table(runs=RUNS, steps=300, warmup=100, agents_per_process=1):
    """Launch a clean and an attacked run of each (algorithm, case); what the stranger sent, what each run reported,
    and the attacked run's lockstep rate over the clean one's (what the attack cost)."""
    from mtd_bringup.launch import launch_run
    from mtd_bringup.processes import DomainLease
    from mtd_core.scenario import load_scenario, resolve_path

    scenario = load_scenario('standard')
    path = str(resolve_path('standard').resolve())
    rows = []
    for algorithm, case in runs:
        clean = launch_run(scenario, path, case, algorithm, 7, 0, steps, warmup, None, agents_per_process=agents_per_process)
        with DomainLease() as lease:
            stranger_proc = start_stranger(lease.domain_id, scenario.n_sensors)
            try:
                attacked = launch_run(scenario, path, case, algorithm, 7, 0, steps, warmup, None,
                                      domain_id=lease.domain_id, agents_per_process=agents_per_process)
            finally:
                stranger_proc.send_signal(2)
                out, _ = stranger_proc.communicate(timeout=30)
        sent = json.loads(out.strip().splitlines()[-1]) if out.strip() else {}
        dropped = collections.Counter()
        for row in attacked['dropped']:
            dropped[(row['node'], row['kind'])] += row['count']
        clean_rate, attacked_rate = lockstep_rate(clean, steps), lockstep_rate(attacked, steps)
        rows.append((algorithm, case, clean['counts'] == attacked['counts'], attacked['dead'], sum(sent.values()),
                     dict(dropped), [r['topic'] for r in attacked['intruders']], clean_rate, attacked_rate))
    print('| algorithm | case | result equals the clean run | dead | messages the stranger sent | dropped (node, kind) '
          '| topics with a stranger named | clean steps/s | attacked steps/s | attacked / clean |')
    print('|---|---|---|---|---|---|---|---|---|---|')
    for algorithm, case, same, dead, sent, dropped, intruders, clean_rate, attacked_rate in rows:
        shown = ', '.join(f'{n} {k}: {c}' for (n, k), c in sorted(dropped.items()))
        print(f'| {algorithm} | {case} | {"yes" if same else "NO"} | {dead} | {sent} | {shown} | {len(intruders)} '
              f'| {clean_rate:.1f} | {attacked_rate:.1f} | {attacked_rate / clean_rate if clean_rate else 0:.2f} |')
    return 0 if all(r[2] and not r[3] for r in rows) else 1


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--stranger', action='store_true', help='be the stranger (in the domain ROS_DOMAIN_ID names)')
    parser.add_argument('--sensors', type=int, default=5)
    parser.add_argument('--seconds', type=float, default=600.0)
    parser.add_argument('--flood-topic', default='/mtd/sensor_1/cmd')
    parser.add_argument('--steps', type=int, default=300, help='the table: measured steps of each launch')
    parser.add_argument('--warmup', type=int, default=100, help='the table: warm-up steps of each launch')
    parser.add_argument('--runs', nargs='+', default=[f'{a}:{c}' for a, c in RUNS], metavar='ALG:CASE',
                        help='the table: the launches, each clean and attacked')
    parser.add_argument('--agents-per-process', type=int, default=1, metavar='K', help='the table: K agents to a process')
    parser.add_argument('attacks', nargs='*', default=list(ATTACKS))
    args = parser.parse_args()
    if args.stranger:
        stranger(args.sensors, set(args.attacks), args.flood_topic, args.seconds)
        return 0
    return table([tuple(r.split(':')) for r in args.runs], args.steps, args.warmup, args.agents_per_process)


if __name__ == '__main__':
    sys.exit(main())
