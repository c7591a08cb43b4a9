"""A dependency-free progress bar on stderr.

On a terminal it redraws one line; elsewhere (a CI log, nohup, a pipe) work of
at least `LINES_FROM` items prints a plain line at every tenth, so a long job
still says how far it is. Work inside one item (`working`: the steps of a
long run) prints a line after HEARTBEAT seconds without one, so no job is
silent for longer, however few items it has.
"""

import sys
import time

LINES_FROM = 10
#: Off a terminal, the most seconds a job that reports its work goes without a line.
HEARTBEAT = 10.0


class Progress:
    def __init__(self, total, label='', stream=None, enabled=None):
        self.total = max(int(total), 1)
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.plain = not self.enabled and enabled is None
        self.lines = self.plain and self.total >= LINES_FROM
        self.done = 0
        self.start = time.monotonic()
        self._last_draw = 0.0
        self._last_line = self.start

    def advance(self, n=1):
        self.done += n
        now = time.monotonic()
        if self.enabled and (now - self._last_draw > 0.1 or self.done >= self.total):
            self._last_draw = now
            self._draw(now)
        elif self.lines and self.done * 10 // self.total > (self.done - n) * 10 // self.total:
            elapsed = now - self.start
            eta = elapsed * (self.total - self.done) / max(self.done, 1)
            self.stream.write(f'{self.label}: {self.done}/{self.total} after {elapsed:.0f} s, eta {eta:.0f} s\n')
            self.stream.flush()
            self._last_line = now

    def working(self, detail):
        """Work inside the current item, `detail` saying how far it is: a line once HEARTBEAT s passed without one."""
        now = time.monotonic()
        if self.enabled and now - self._last_draw > 1.0:
            self._last_draw = now
            self._draw(now, f' ({detail})')
        elif self.plain and now - self._last_line >= HEARTBEAT:
            self._last_line = now
            self.stream.write(f'{self.label}: {self.done}/{self.total}, {detail}, after {now - self.start:.0f} s\n')
            self.stream.flush()

    def _draw(self, now, detail=''):
        frac = min(self.done / self.total, 1.0)
        width = 30
        bar = '#' * int(frac * width) + '-' * (width - int(frac * width))
        elapsed = now - self.start
        eta = elapsed / frac - elapsed if frac > 0 else 0.0
        self.stream.write(f'\r{self.label} [{bar}] {self.done}/{self.total} {elapsed:5.0f}s eta {eta:4.0f}s{detail}\033[K')
        self.stream.flush()

    def close(self):
        if self.enabled:
            self.stream.write('\n')
            self.stream.flush()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
