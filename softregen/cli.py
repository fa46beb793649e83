"""The `softregen` command line: one subcommand per experiment step of the paper.

Each subcommand is a pair: ``_add_<name>(subparsers)`` declares its arguments and
``_cmd_<name>(args)`` runs it, importing the heavy modules it needs only when called, so that
``softregen --help`` stays fast. Errors the user can fix (bad files, bad shapes) are printed
as one line and exit with status 2, never as a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys

from . import __version__


class UserError(Exception):
    """An error caused by the command's input, reported without a traceback."""


# --- info ---------------------------------------------------------------------------------

def _add_info(sub):
    p = sub.add_parser("info", help="describe a robot file: shape, voxel counts, pieces")
    p.add_argument("robots", nargs="+", metavar="ROBOT", help=".vxa or .npy morphology")
    p.add_argument("--json", action="store_true", help="one JSON object per robot")
    p.set_defaults(func=_cmd_info)


def _cmd_info(args):
    from . import morphology

    for path in args.robots:
        m = morphology.load(path)
        _, pieces = morphology.components(m)
        row = {"file": path, "shape_zyx": list(m.shape), "voxels": morphology.num_voxels(m),
               "pieces": pieces, "counts": morphology.counts(m)}
        print(json.dumps(row) if args.json else
              f"{path}: shape {m.shape}, {row['voxels']} voxels in {pieces} piece(s), {row['counts']}")
    return 0


# --- convert ------------------------------------------------------------------------------

def _add_convert(sub):
    p = sub.add_parser("convert", help="convert a robot between .vxa and .npy")
    p.add_argument("source", metavar="ROBOT")
    p.add_argument("dest", metavar="OUT", help="output file; its suffix (.vxa or .npy) picks the format")
    p.set_defaults(func=_cmd_convert)


def _cmd_convert(args):
    from . import morphology

    morphology.save(morphology.load(args.source), args.dest)
    print(args.dest)
    return 0


# --- registry -----------------------------------------------------------------------------

SUBCOMMANDS = [_add_info, _add_convert]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="softregen",
        description="Grow, evolve, simulate and regenerate soft voxel robots "
                    "(Horibe et al., severe damage recovery in evolving soft robots).",
    )
    parser.add_argument("--version", action="version", version=f"softregen {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for add in SUBCOMMANDS:
        add(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from .morphology import MorphologyError

    try:
        return int(args.func(args) or 0)
    except (UserError, MorphologyError, FileNotFoundError) as e:
        print(f"softregen {args.command}: error: {e}", file=sys.stderr)
        return 2
