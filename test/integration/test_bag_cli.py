"""``dcreact bag info`` and ``dcreact bag recover``."""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import pytest
from helpers.bags import T0_NS, joint_state
from rclpy.serialization import serialize_message

from dcreact_ros.bag import BagWriter
from dcreact_ros.cli import bag as bag_cli
from dcreact_ros.cli.main import COMMAND_MODULES, CliError, build_parser


def parser() -> argparse.ArgumentParser:
    """The ``dcreact`` parser; ``bag`` is registered here too until cli/main.py lists it."""
    if "bag" in COMMAND_MODULES:
        return build_parser()
    out = argparse.ArgumentParser(prog="dcreact")
    subparsers = out.add_subparsers(dest="command")
    bag_cli.register(subparsers)
    return out


def run(*argv: str) -> int:
    args = parser().parse_args(list(argv))
    return int(args.func(args))


def killed_bag(tmp_path: Path) -> tuple[Path, Path]:
    """A finished bag, and a copy taken while it was being written (after 400 of its 600 messages)."""
    bag = tmp_path / "bag"
    writer = BagWriter(bag, chunk_size_bytes=8192)
    topic = writer.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    for k in range(600):
        writer.write(topic, serialize_message(joint_state(T0_NS + k * 1_000_000, k)), T0_NS + k * 1_000_000)
        if k == 399:
            writer.flush()
            shutil.copytree(bag, tmp_path / "killed")
    writer.close()
    return bag, tmp_path / "killed"


def test_info_and_recover(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag, killed = killed_bag(tmp_path)
    assert run("bag", "info", str(bag)) == 0
    text = capsys.readouterr().out
    assert "/joint_states" in text and "600 messages" in text and "INCOMPLETE" not in text

    assert run("bag", "info", str(killed)) == 1  # unfinished: says so, and how to fix it
    text = capsys.readouterr().out
    assert "INCOMPLETE" in text and f"dcreact bag recover {killed}" in text

    assert run("bag", "recover", str(killed), "--json") == 0
    report = json.loads(capsys.readouterr().out)
    assert report["recovered"] is True and report["message_count"] == 400
    assert report["files"][0]["backup"] == "bag_0.mcap.orig"  # the copy keeps the original file names
    (topic,) = report["topics"]
    assert topic["message_count"] == 400
    assert (topic["first_log_time_ns"], topic["last_log_time_ns"]) == (T0_NS, T0_NS + 399 * 1_000_000)

    assert run("bag", "info", str(killed), "--json") == 0
    info = json.loads(capsys.readouterr().out)
    assert info["complete"] is True and info["message_count"] == 400
    assert [t["message_count"] for t in info["topics"]] == [400]

    assert run("bag", "recover", str(killed)) == 0  # again: nothing to do
    text = capsys.readouterr().out
    assert "intact" in text and "400 messages" in text


def test_errors_are_one_line(tmp_path: Path) -> None:
    with pytest.raises(CliError, match="not a rosbag2 bag"):
        run("bag", "info", str(tmp_path))
    with pytest.raises(CliError, match="no MCAP file"):
        run("bag", "recover", str(tmp_path))
    with pytest.raises(SystemExit):
        run("bag")  # an action is required
