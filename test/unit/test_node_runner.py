"""What a node's process does before ROS starts: the scheduling it is asked for, read from its command line."""

from __future__ import annotations

from pathlib import Path

from dcreact_ros.bench import floor_rate
from dcreact_ros.ros.node_runner import requested_priority


def test_priority_from_a_parameter_on_the_command_line() -> None:
    assert requested_priority(["lwr_sim", "--ros-args", "-p", "realtime_priority:=40"], "lwr_sim") == 40
    assert requested_priority(["x", "--ros-args", "--param", "lwr_sim:realtime_priority:=7"], "lwr_sim") == 7
    assert requested_priority(["x", "--ros-args", "-p", "other:realtime_priority:=7"], "lwr_sim") == 0
    assert requested_priority(["x", "-p", "realtime_priority:=3"], "lwr_sim") == 0  # not a ROS argument
    assert requested_priority(["x", "--ros-args", "-p", "realtime_priority:=high"], "lwr_sim") == 0


def test_priority_from_a_params_file_the_later_one_wins(tmp_path: Path) -> None:
    first = tmp_path / "a.yaml"
    first.write_text("lwr_sim:\n  ros__parameters:\n    realtime_priority: 30\n")
    second = tmp_path / "b.yaml"
    second.write_text("/**:\n  ros__parameters:\n    realtime_priority: 20\n")
    args = ["x", "--ros-args", "--params-file", str(first)]
    assert requested_priority(args, "lwr_sim") == 30
    assert requested_priority(args, "reaction_controller") == 0
    assert requested_priority([*args, "--params-file", str(second)], "reaction_controller") == 20
    assert requested_priority([*args, "-p", "realtime_priority:=10"], "lwr_sim") == 10
    assert requested_priority(["x", "--ros-args", "--params-file", str(tmp_path / "missing.yaml")], "lwr_sim") == 0


def test_floor_rate_is_the_largest_multiple_of_100_hz_three_round_trips_allow() -> None:
    assert floor_rate(200.0) == 1000  # 1e6 / 600 = 1667 Hz, capped at 1 kHz
    assert floor_rate(400.0) == 800  # 833 Hz
    assert floor_rate(1000.0) == 300  # 333 Hz
    assert floor_rate(1e5) == 100  # never below 100 Hz
