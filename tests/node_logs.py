"""Waiting on what a launch's nodes log, for tests that must act once a run is under way."""

import contextlib
import os
import time
from pathlib import Path

import psutil


def wait_for_the_evaluator_to_join(launcher, within=120.0):
    """Until the evaluator under `launcher` logs that it joined: the world and every agent are matched, the world starts.

    A node's log is its stdout (mtd_bringup.processes.ProcessGroup), found through /proc.
    """
    deadline = time.monotonic() + within
    while time.monotonic() < deadline:
        for child in psutil.Process(launcher.pid).children(recursive=True):
            with contextlib.suppress(psutil.Error, OSError):
                if any(part.endswith('mtd_evaluator/evaluator') for part in child.cmdline()):
                    if 'joined after' in Path(os.readlink(f'/proc/{child.pid}/fd/1')).read_text(errors='replace'):
                        return
        time.sleep(0.1)
    raise AssertionError(f'the evaluator did not join within {within:g} s')
