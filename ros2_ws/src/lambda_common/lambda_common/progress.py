"""Progress of long commands (experiment, compare, bench): one updating line on a terminal
(tqdm), a few plain lines otherwise (CI logs), never a scroll of lines. ROS-free."""
from __future__ import annotations

import sys

from tqdm import tqdm


class Progress:
    """``update(done, **figures)`` with ``done`` in [0, total]; ``close()`` ends the line.

    On a terminal: a tqdm bar (elapsed time, rate, the figures as its postfix). Elsewhere: one
    line at each quarter, with the figures.
    """

    def __init__(self, total: float, description: str, unit: str = 'it', stream=None):
        self.total = float(total)
        self.description = description
        self.stream = stream or sys.stdout
        self.terminal = self.stream.isatty()
        self._bar = tqdm(total=total, desc=description, unit=unit, file=self.stream,
                         dynamic_ncols=True, leave=True) if self.terminal else None
        self._done = 0.0
        self._next_quarter = 1

    def update(self, done: float, **figures) -> None:
        done = min(max(float(done), 0.0), self.total)
        text = ', '.join(f'{k.replace("_", " ")} {v}' for k, v in figures.items())
        if self._bar is not None:
            self._bar.update(done - self._done)
            if figures:
                self._bar.set_postfix_str(text, refresh=False)
        else:
            while self.total > 0 and done >= self._next_quarter * self.total / 4:
                print(f'{self.description}: {25 * self._next_quarter} %'
                      + (f' ({text})' if text else ''), file=self.stream, flush=True)
                self._next_quarter += 1
        self._done = done

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
