"""``gait-sim``: entry point; a static table of verbs, each imported only when used.

Every verb module has ``DESCRIPTION``, ``add_arguments(parser)`` and ``main(args) -> int``.
A ``GaitInputError`` (bad file, setting or value) prints one line and returns 2, like
argparse's own usage errors; so does an ``OSError`` (an output path the file system refuses:
permissions, a full disk); Ctrl-C returns 130; anything else is a bug and keeps its
traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from gait_contract.errors import GaitInputError

PROG = 'gait-sim'

VERBS: dict[str, tuple[str, str]] = {
    'model': ('gait_sim.cli.model', "print a subject's segment parameters, B1, A and modes"),
    'run': ('gait_sim.cli.run', 'run the node graph offline and write bag, metrics, figures'),
    'compare': ('gait_sim.cli.compare', 'recompute metrics and figures from recorded bags'),
    'bench': ('gait_sim.cli.bench', 'benchmark MPC solve time and real-time factor'),
    'batch': ('gait_sim.cli.batch', 'run every trial x setting of a grid; one results table'),
    'replay': ('gait_sim.cli.replay', 'stream a recorded bag to Foxglove, like ros2 bag play'),
}


def build_parser(verb: str | None = None) -> argparse.ArgumentParser:
    """The parser; only ``verb``'s module is imported (``--help`` stays instant)."""
    parser = argparse.ArgumentParser(
        prog=PROG, description='Human gait simulator: end-point NMPC on a 5-link biped.')
    sub = parser.add_subparsers(dest='verb', metavar='VERB', required=True)
    for name, (module, help_text) in VERBS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name == verb:
            importlib.import_module(module).add_arguments(p)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``gait-sim``; returns the exit code."""
    args_in = list(sys.argv[1:] if argv is None else argv)
    verb = next((a for a in args_in if a in VERBS), None)
    parser = build_parser(verb)
    args = parser.parse_args(args_in)
    module = importlib.import_module(VERBS[args.verb][0])
    try:
        return int(module.main(args))
    except GaitInputError as err:
        print(f'{PROG}: error: {err}', file=sys.stderr)
        return 2
    except OSError as err:  # the file system refused an output path (permissions, space, ...)
        where = f'{err.filename}: ' if err.filename else ''
        print(f'{PROG}: error: {where}{err.strerror or err}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f'{PROG}: interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
