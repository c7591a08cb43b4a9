"""`mtd discovery-server`: the Fast DDS discovery server of a run across routers, and nothing left behind.

The wheels ship the server binary; their `fastdds discovery` wrapper starts it
as a child and leaves it running when the wrapper itself is killed. Here the
server dies with its parent whatever kills the parent (PR_SET_PDEATHSIG), and
SIGINT or SIGTERM stop it cleanly.
"""

import signal
import subprocess
import sys
from pathlib import Path

from .errors import UsageError
from .processes import die_with_parent

SERVER = Path(sys.prefix) / 'bin' / 'fast-discovery-server'
def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def main(args):
    if not SERVER.is_file():
        raise UsageError(f'no Fast DDS discovery server at {SERVER}: is ros-jazzy-rmw-fastrtps-cpp installed?')
    command = [str(SERVER), '-i', str(args.server_id), '-l', args.listen, '-p', str(args.port)]
    for sig in (signal.SIGINT, signal.SIGTERM):     # SIGINT too: a background job starts with it ignored
        signal.signal(sig, _raise_interrupt)
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            preexec_fn=die_with_parent, start_new_session=True)
    print(f'mtd discovery-server: server {args.server_id} on {args.listen}:{args.port}; every node of the run needs '
          f'ROS_DISCOVERY_SERVER (mtd launch --discovery server={args.listen}:{args.port}); Ctrl-C stops it',
          flush=True)
    try:
        for line in proc.stdout:
            print(f'  {line.rstrip()}', flush=True)
        code = proc.wait()
    except KeyboardInterrupt:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        print('mtd discovery-server: stopped')
        return 0
    if code != 0:
        print(f'mtd discovery-server: error: the server exited with code {code}', file=sys.stderr)
        return 1
    return 0
