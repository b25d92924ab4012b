"""delay-rl: experiments, bringup, bag tools and benchmarks of delay_rl_ros.

Each subcommand lives in its own module ``delay_rl_ros.cli.<name>`` with
``register(subparsers)`` (adds its parser and sets ``func``) so the command line stays one small
dispatcher. Errors in user input end as one line on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# Subcommand modules, in the order ``--help`` lists them.
SUBCOMMANDS: tuple[str, ...] = (
    "demo",
    "experiment",
    "sweep",
    "bringup",
    "bag",
    "replay",
    "learn_from_bag",
    "train",
    "sim_to_live",
    "sim_to_real",
    "analyze",
    "bench",
    "identify",
    "warmup",
)


class UsageError(ValueError):
    """Bad user input: printed as ``delay-rl: error: ...`` with exit code 2."""


def words_stream(as_json: bool):
    """Where a command's words go: stderr when its stdout holds the JSON report (``--json``),
    so that ``delay-rl ... --json | jq`` reads only JSON; stdout otherwise."""
    return sys.stderr if as_json else sys.stdout


def add_command(subparsers, name: str, help: str,  # noqa: A002 - argparse's word
                description: str | None) -> argparse.ArgumentParser:
    """A subcommand's parser whose ``--help`` shows ``description`` (its module docstring, as
    a rule) as written."""
    return subparsers.add_parser(name, help=help, description=description,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="delay-rl", description="Memoryless TD learning under control delay (ROS 2).")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMANDS:
        importlib.import_module(f"delay_rl_ros.cli.{name}").register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except (UsageError, ValueError, FileNotFoundError) as exc:
        print(f"delay-rl {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"delay-rl {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
