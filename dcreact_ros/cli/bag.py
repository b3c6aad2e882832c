"""``dcreact bag``: inspect a rosbag2 MCAP bag, or recover one whose recorder was killed.

- ``dcreact bag info BAG_DIR [--json]``: files, duration, per-topic counts and QoS, and
  whether every file is finished.
- ``dcreact bag recover BAG_DIR [--json]``: after a SIGKILL, keep every complete chunk,
  rewrite the files with index and summary (originals kept as ``*.mcap.orig``) and
  metadata.yaml with the true counts. Running it again changes nothing.
"""

from __future__ import annotations

import argparse
import json

from dcreact_ros.bag.reader import bag_info
from dcreact_ros.bag.recover import RecoveryError, recover_bag
from dcreact_ros.bag.writer import BagError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("bag", help="inspect or recover a rosbag2 MCAP bag")
    commands = parser.add_subparsers(dest="bag_command", metavar="ACTION")
    commands.required = True
    info = commands.add_parser("info", help="what a bag holds, and whether it is finished")
    info.add_argument("bag_dir", metavar="BAG_DIR", help="the bag directory (holding metadata.yaml)")
    info.add_argument("--json", action="store_true", help="print JSON instead of text")
    info.set_defaults(func=run_info)
    recover = commands.add_parser("recover", help="make a bag whose recorder was killed readable, with true counts")
    recover.add_argument("bag_dir", metavar="BAG_DIR", help="the bag directory")
    recover.add_argument("--json", action="store_true", help="print the report as JSON")
    recover.set_defaults(func=run_recover)


def run_info(args: argparse.Namespace) -> int:
    """Print the bag's summary; exit code 1 when a file is unfinished (needs ``recover``)."""
    from dcreact_ros.cli.main import CliError

    try:
        info = bag_info(args.bag_dir)
    except BagError as exc:
        raise CliError(str(exc)) from exc
    print(json.dumps(info.to_dict(), indent=2) if args.json else info.format())
    return 0 if info.complete else 1


def run_recover(args: argparse.Namespace) -> int:
    """Recover the bag and print per file what was done and per topic what was kept."""
    from dcreact_ros.cli.main import CliError

    try:
        report = recover_bag(args.bag_dir)
    except (RecoveryError, OSError) as exc:
        raise CliError(str(exc)) from exc
    print(json.dumps(report.to_dict(), indent=2) if args.json else report.format())
    return 0
