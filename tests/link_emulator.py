"""A lossy, delaying network link between two network namespaces, for the several-hosts test.

`tc netem` would be the usual tool, but a kernel may be built without it (CONFIG_NET_SCH_NETEM
not set: "Specified qdisc kind is unknown"). So the link is a TUN device
in each namespace, joined by this process, which forwards every IP packet after a fixed delay and
drops a seeded random fraction (independently per packet and direction), like
`netem delay <d> loss <p>`. It runs under SCHED_FIFO above the robot's processes, as the kernel's
packet path would, and measures the delay it actually gave every packet.

    python link_emulator.py NS_A ADDR_A NS_B ADDR_B [--delay-ms 1] [--loss 0.01] [--seed 1]

Prints ``ready`` once both ends are up. SIGUSR1 cuts the link (every packet dropped from then on);
SIGTERM or SIGINT ends it and prints the statistics as one JSON line: packets forwarded and
dropped per direction, and the delays given (us: p50, p99, max).
"""
from __future__ import annotations

import argparse
import collections
import fcntl
import json
import os
import random
import select
import signal
import struct
import subprocess
import time

import numpy as np

TUNSETIFF = 0x400454CA
IFF_TUN, IFF_NO_PI = 0x0001, 0x1000
PRIORITY = 90             # above the robot's SCHED_FIFO 80: the link is not what is measured


def open_tun(name: str) -> int:
    """A TUN device ``name`` (IP packets without extra header), read and written through the fd;
    it stays attached to the fd when moved into another namespace."""
    fd = os.open('/dev/net/tun', os.O_RDWR | os.O_NONBLOCK)
    fcntl.ioctl(fd, TUNSETIFF, struct.pack('16sH', name.encode(), IFF_TUN | IFF_NO_PI))
    return fd


def configure(name: str, namespace: str, address: str, peer: str) -> None:
    """Move the device into ``namespace`` as a point-to-point link ``address`` -> ``peer``, with
    the multicast route DDS discovery needs."""
    for cmd in (['ip', 'link', 'set', name, 'netns', namespace],
                ['ip', '-n', namespace, 'addr', 'add', f'{address}/32', 'peer', f'{peer}/32',
                 'dev', name],
                ['ip', '-n', namespace, 'link', 'set', name, 'up', 'multicast', 'on'],
                ['ip', '-n', namespace, 'route', 'add', '224.0.0.0/4', 'dev', name]):
        subprocess.run(cmd, check=True, capture_output=True, text=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('namespace_a')
    parser.add_argument('address_a')
    parser.add_argument('namespace_b')
    parser.add_argument('address_b')
    parser.add_argument('--delay-ms', type=float, default=1.0)
    parser.add_argument('--loss', type=float, default=0.01, help='fraction of packets dropped')
    parser.add_argument('--seed', type=int, default=1)
    args = parser.parse_args(argv)
    if not (0.0 <= args.loss <= 1.0) or not (0.0 <= args.delay_ms <= 1000.0):
        parser.error('--loss must be in [0, 1] and --delay-ms in [0, 1000]')

    tag = f'{os.getpid() % 100000}'
    names = (f'lka{tag}', f'lkb{tag}')
    fds = [open_tun(n) for n in names]
    configure(names[0], args.namespace_a, args.address_a, args.address_b)
    configure(names[1], args.namespace_b, args.address_b, args.address_a)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(PRIORITY))
    except OSError:
        pass                                    # unprivileged: normal scheduling
    state = {'run': True, 'cut': False}
    signal.signal(signal.SIGTERM, lambda *_: state.update(run=False))
    signal.signal(signal.SIGINT, lambda *_: state.update(run=False))
    signal.signal(signal.SIGUSR1, lambda *_: state.update(cut=True))
    print('ready', flush=True)

    rng = random.Random(args.seed)
    delay = args.delay_ms * 1e-3
    queue: collections.deque = collections.deque()  # (due, direction, packet, time in); FIFO
    forwarded, dropped, cut_dropped = [0, 0], [0, 0], [0, 0]
    delays = []
    while state['run']:
        timeout = max(0.0, queue[0][0] - time.monotonic()) if queue else 0.1
        try:
            ready, _, _ = select.select(fds, [], [], timeout)
        except InterruptedError:
            continue
        for fd in ready:
            direction = fds.index(fd)
            while True:
                try:
                    packet = os.read(fd, 65536)
                except BlockingIOError:
                    break
                t_in = time.monotonic()
                if state['cut']:
                    cut_dropped[direction] += 1
                elif rng.random() < args.loss:
                    dropped[direction] += 1
                else:
                    queue.append((t_in + delay, direction, packet, t_in))
        now = time.monotonic()
        while queue and queue[0][0] <= now:
            _, direction, packet, t_in = queue.popleft()
            try:
                os.write(fds[1 - direction], packet)
            except OSError:
                continue                        # the far end is down (namespace removed)
            forwarded[direction] += 1
            delays.append(time.monotonic() - t_in)
    d = np.array(delays or [np.nan]) * 1e6
    print(json.dumps({'forwarded': forwarded, 'dropped': dropped, 'cut_dropped': cut_dropped,
                      'delay_us': {'p50': float(np.percentile(d, 50)),
                                   'p99': float(np.percentile(d, 99)),
                                   'max': float(np.max(d))}}), flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
