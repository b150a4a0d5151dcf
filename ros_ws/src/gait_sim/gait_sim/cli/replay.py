"""``gait-sim replay BAG --live``: stream a recorded bag to Foxglove, like ``ros2 bag play``.

No ROS needed: the bag's raw CDR messages and its own schemas go out on a Foxglove WebSocket
(``gait_sim.live``), paced to the recorded log times (``--rate`` times faster).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from gait_sim.cli._types import positive_float

DESCRIPTION = 'stream a recorded bag to Foxglove, like ros2 bag play'

SETTLE_S = 0.5
"""With ``--wait``: time given to a client after its first subscription to subscribe to the
topics of its other panels (s)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``gait-sim replay``."""
    from gait_sim.live import DEFAULT_HOST, DEFAULT_PORT

    parser.add_argument('bag', type=Path, metavar='BAG',
                        help='rosbag2 bag directory (metadata.yaml + .mcap), a run directory '
                             'holding bag/, or an .mcap file')
    parser.add_argument('--live', action='store_true',
                        help='serve the bag on a Foxglove WebSocket (the only output of replay)')
    parser.add_argument('--host', default=DEFAULT_HOST,
                        help=f'address to serve on (default {DEFAULT_HOST}, loopback)')
    parser.add_argument('--port', type=int, default=DEFAULT_PORT,
                        help=f'WebSocket port (default {DEFAULT_PORT}; 0 = any free port)')
    parser.add_argument('--rate', type=positive_float, default=1.0, metavar='X',
                        help='speed-up: bag seconds per wall second (default 1, real time)')
    parser.add_argument('--wait', action='store_true',
                        help='start streaming only once a Foxglove client subscribes')


def main(args: argparse.Namespace) -> int:
    """Stream the bag; 0 when all of it was sent, 130 on Ctrl-C."""
    from gait_contract.errors import GaitInputError
    from gait_sim.live import LiveServer, bag_channels, replay_bag

    if not args.live:
        raise GaitInputError('replay streams a bag to Foxglove only: add --live '
                             '(gait-sim compare BAG recomputes metrics and figures)')
    channels = bag_channels(args.bag)  # a bad bag fails here, before anything is served
    with LiveServer(args.host, args.port, topics=()) as live:
        for info in channels.values():
            live.add_channel(info)
        print(f'gait-sim: serving {args.bag} ({len(channels)} topics) as a Foxglove WebSocket '
              f'on {live.url}', flush=True)
        try:
            if args.wait:
                print('gait-sim: waiting for a Foxglove client to subscribe (Ctrl-C stops)',
                      flush=True)
                live.wait_for_subscriber()
                time.sleep(SETTLE_S)
            stats = replay_bag(args.bag, live, rate=args.rate)
        except KeyboardInterrupt:
            print(f'gait-sim: replay interrupted after {live.sent} messages sent',
                  file=sys.stderr)
            return 130
    print(f'replayed {stats.messages} messages ({stats.bag_span_s:.2f} s of bag) in '
          f'{stats.wall_s:.2f} s at --rate {args.rate:g}')
    return 0
