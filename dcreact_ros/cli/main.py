"""``dcreact``: run the paper's scenarios, analyse bags, benchmark, inspect the model.

Each sub-command lives in its own module of :mod:`dcreact_ros.cli` and exposes
``register(subparsers)``, which adds its parser and sets ``func`` to a callable
taking the parsed namespace and returning the exit code.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

#: Sub-command modules, in the order ``dcreact --help`` lists them.
COMMAND_MODULES = ("run", "analyze", "bench", "bag", "info")


class CliError(Exception):
    """A user error: printed as one line, exit code 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dcreact",
        description="dcreact_ros: dynamically-consistent collision reaction for the KUKA LWR IV+.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    subparsers.required = True
    for name in COMMAND_MODULES:
        importlib.import_module(f"dcreact_ros.cli.{name}").register(subparsers)
    return parser


#: Options whose value is a comma-separated list of numbers, which may start with a minus sign.
VECTOR_OPTIONS = ("--q", "--q0", "--direction", "--time-range", "--thresholds")


def _join_vector_values(argv: Sequence[str]) -> list[str]:
    """Turn ``--q0 -0.44,0.9`` into ``--q0=-0.44,0.9`` so argparse does not read it as an option."""
    out: list[str] = []
    it = iter(range(len(argv)))
    for i in it:
        token = argv[i]
        if token in VECTOR_OPTIONS and i + 1 < len(argv) and argv[i + 1][:1] == "-" and argv[i + 1][1:2].isdigit():
            out.append(f"{token}={argv[i + 1]}")
            next(it, None)
        else:
            out.append(token)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(_join_vector_values(list(sys.argv[1:] if argv is None else argv)))
    try:
        return int(args.func(args) or 0)
    except CliError as exc:
        print(f"dcreact {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"dcreact {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
