"""Tiny programs run inside the network-namespace hosts of tests/netns.py: a DDS talker and listener, a UDP counter.

One line of output per event, flushed at once, so a test can read arrivals as they happen:
`sent N`, `matched`, `recv N T` (T the receive time on CLOCK_MONOTONIC, which all namespaces share),
`acked True|False`, `done N`; `udp N` for the UDP counter (distinct numbered datagrams before the sender's END).
"""

import argparse
import socket
import sys
import time

TOPIC = 'netns_probe'


def _qos(depth):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def talk(args):
    """Wait for a listener (a volatile stream loses what is sent before matching), send, wait until all is acked."""
    import rclpy
    from std_msgs.msg import String
    rclpy.init()
    node = rclpy.create_node('netns_talker')
    pub = node.create_publisher(String, TOPIC, _qos(args.depth))
    deadline = time.monotonic() + args.match_timeout
    while pub.get_subscription_count() == 0:
        if time.monotonic() > deadline:
            print('unmatched', flush=True)
            return 1
        time.sleep(0.05)
    print('matched', flush=True)
    n = 0
    while args.count == 0 or n < args.count:
        n += 1
        pub.publish(String(data=str(n)))
        print(f'sent {n}', flush=True)
        time.sleep(1.0 / args.rate)
    from rclpy.duration import Duration
    acked = pub.wait_for_all_acked(Duration(seconds=args.ack_timeout))
    print(f'acked {acked}', flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


def listen(args):
    """Print each sample as it arrives; stop at --count samples or after --timeout seconds."""
    import rclpy
    from std_msgs.msg import String
    rclpy.init()
    node = rclpy.create_node('netns_listener')
    got = []

    def on_msg(msg):
        got.append(int(msg.data))
        print(f'recv {msg.data} {time.monotonic():.3f}', flush=True)

    node.create_subscription(String, TOPIC, on_msg, _qos(args.depth))
    print('listening', flush=True)
    deadline = time.monotonic() + args.timeout
    while time.monotonic() < deadline and (args.count == 0 or len(set(got)) < args.count):
        rclpy.spin_once(node, timeout_sec=0.1)
    print(f'done {len(set(got))}', flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0 if args.count and len(set(got)) >= args.count else 1


END = b'end'
SO_RCVBUFFORCE = 33  # Linux <asm-generic/socket.h>; the socket module does not name it


def udp_send(args):
    """Numbered datagrams, then END many times over, so a lossy link still tells the receiver it is over."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for i in range(args.count):
        sock.sendto(str(i).encode(), (args.address, args.port))
        time.sleep(args.interval)
    for _ in range(args.ends):
        sock.sendto(END, (args.address, args.port))
        time.sleep(0.002)
    return 0


def udp_recv(args):
    """Count distinct numbered datagrams until END (or --timeout).

    Ending on END, not on a quiet spell, keeps a sender stalled by a busy machine from being counted
    as loss; the 4 MiB receive buffer (forced: we are root in the namespace) keeps a receiver stalled
    the same way from overflowing its socket.
    """
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, 4 << 20)
    except PermissionError:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    sock.bind(('0.0.0.0', args.port))
    print('bound', flush=True)
    seen = set()
    deadline = time.monotonic() + args.timeout
    sock.settimeout(0.2)
    while time.monotonic() < deadline:
        try:
            datagram = sock.recv(64)
        except socket.timeout:
            continue
        if datagram == END:
            break
        seen.add(datagram)
    print(f'udp {len(seen)}', flush=True)
    return 0


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    sub = parser.add_subparsers(dest='mode', required=True)
    p = sub.add_parser('talk')
    p.add_argument('--count', type=int, default=0, help='0: until killed')
    p.add_argument('--rate', type=float, default=50.0)
    p.add_argument('--depth', type=int, default=1000)
    p.add_argument('--match-timeout', type=float, default=20.0)
    p.add_argument('--ack-timeout', type=float, default=20.0)
    p.set_defaults(func=talk)
    p = sub.add_parser('listen')
    p.add_argument('--count', type=int, default=0)
    p.add_argument('--depth', type=int, default=1000)
    p.add_argument('--timeout', type=float, default=20.0)
    p.set_defaults(func=listen)
    p = sub.add_parser('udp-send')
    p.add_argument('address')
    p.add_argument('--port', type=int, default=17411)
    p.add_argument('--count', type=int, default=2000)
    p.add_argument('--interval', type=float, default=0.0005)
    p.add_argument('--ends', type=int, default=100, help='END datagrams sent after the numbered ones')
    p.set_defaults(func=udp_send)
    p = sub.add_parser('udp-recv')
    p.add_argument('--port', type=int, default=17411)
    p.add_argument('--timeout', type=float, default=30.0)
    p.set_defaults(func=udp_recv)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == '__main__':
    sys.exit(main())
