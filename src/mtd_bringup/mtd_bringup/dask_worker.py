"""Preloaded into the worker processes of the LocalCluster `mtd experiments` starts.

A terminal's Ctrl-C reaches every process of the group: the workers would each print a
KeyboardInterrupt traceback. They ignore it instead, and the client closes the cluster as it
stops (a worker whose client is killed outright exits with it: Dask watches the parent).
"""

import signal


def dask_setup(worker):
    signal.signal(signal.SIGINT, signal.SIG_IGN)
