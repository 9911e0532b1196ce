"""Lockstep's flow control towards the readers: a node that runs as fast as the computation
goes waits, now and then, until its reliable readers have acknowledged what it published.

A reliable writer keeps its last ``depth`` samples; one that runs ahead of a reader (a loaded
recorder) overwrites samples before the reader had them, and the recording has gaps. DDS
repairs a lost sample only while the writer still holds it, and a reader acknowledges a sample
once it is in its history. So in lockstep every writer keeps two windows of samples
(``lockstep_depth``) and the node waits for all acknowledgements after each window
(``ReaderPacing``); a reader that keeps all it has not taken yet (the recorder: KEEP_ALL) then
holds the node back when it falls behind, instead of losing samples. Acknowledgements come with
the writers' heartbeats (100 ms, config/fastdds.xml), so a wait takes up to a heartbeat: one
per window.
"""
from __future__ import annotations

import math
import time

from rclpy.duration import Duration
from rclpy.qos import QoSProfile

LOCKSTEP_WINDOW = 4000    # samples of a loop-rate topic published between two waits (each wait
                          # takes up to a heartbeat: at 2000, 5-10 % of the loop's publisher's time)
ACK_PATIENCE_S = 10.0     # s a silent reader (stalled, or dead and not yet unmatched) is waited for


def lockstep_depth(qos: QoSProfile, every: int = 1) -> QoSProfile:
    """``qos`` deep enough to hold two pacing windows of a topic published every ``every``
    loop samples (in place; returned)."""
    qos.depth = max(qos.depth, math.ceil(2 * LOCKSTEP_WINDOW / every) + 10)
    return qos


class ReaderPacing:
    """After ``window`` samples published (``published``), wait until every matched reliable
    reader of ``publishers`` has acknowledged all they published. The wait runs on the calling
    thread and holds it (rclpy keeps the GIL while it waits): in lockstep that is the point.
    A reader silent for ``patience_s`` is given up for that window, with a warning on
    ``logger`` (it may lose samples; ``given_up`` counts these waits)."""

    def __init__(self, publishers: list, logger, window: int = LOCKSTEP_WINDOW,
                 patience_s: float = ACK_PATIENCE_S):
        if window < 1 or not patience_s > 0:
            raise ValueError(f'window must be >= 1 and patience_s > 0, got {window}, '
                             f'{patience_s}')
        self.publishers, self.logger = list(publishers), logger
        self.window, self.patience_s = window, patience_s
        self.unacknowledged = 0     # samples published since the last wait
        self.given_up = 0
        self._slice = Duration(seconds=min(1.0, patience_s))

    def published(self, samples: int = 1) -> None:
        self.unacknowledged += samples
        if self.unacknowledged < self.window:
            return
        start = time.monotonic()
        for pub in self.publishers:
            told = False
            while not pub.wait_for_all_acked(self._slice):
                if not told:     # the run stalls: say why (a goal may abort on it)
                    told = True
                    self.logger.warning(f'waiting for a reader of {pub.topic_name} to '
                                        'acknowledge (lockstep keeps every sample)')
                if time.monotonic() - start >= self.patience_s:
                    self.given_up += 1
                    self.logger.warning(
                        f'a reader of {pub.topic_name} has not acknowledged for '
                        f'{self.patience_s:.0f} s: going on without it (it may lose samples; '
                        f'{self.given_up} such waits so far)')
                    break
        self.unacknowledged = 0
