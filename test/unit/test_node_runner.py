"""What a node's process does around its loop: the scheduling it is asked for, read from its command line before
ROS starts, and the CPU latency limit and the idle polling its nodes ask for."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

from dcreact_ros.bench import floor_rate
from dcreact_ros.cpu_latency import NO_LIMIT_US, CpuLatencyHold
from dcreact_ros.ros.node_runner import _hold_idle_poll, _hold_latency, requested_priority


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


class _Logger:
    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def info(self, text: str) -> None:
        self.lines.append(("info", text))

    def warning(self, text: str) -> None:
        self.lines.append(("warning", text))


class _Node:
    """What _hold_latency (_hold_idle_poll) asks of a node: its ``cpu_latency_us`` (``idle_poll``) if declared, and
    its logger."""

    def __init__(self, value: object = None, parameter: str = "cpu_latency_us") -> None:
        self.value, self.parameter, self.logger = value, parameter, _Logger()

    def has_parameter(self, name: str) -> bool:
        return name == self.parameter and self.value is not None

    def get_parameter(self, name: str) -> SimpleNamespace:
        return SimpleNamespace(value=self.value)

    def get_logger(self) -> _Logger:
        return self.logger


def test_the_process_holds_the_lowest_limit_its_nodes_ask_for_and_ignores_a_malformed_one(tmp_path: Path) -> None:
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    latency = CpuLatencyHold(device)
    low, high, none, text, huge = _Node(3), _Node(50), _Node(-1), _Node("0"), _Node(NO_LIMIT_US + 1)
    _hold_latency((high, low, none, text, huge, _Node()), latency)  # type: ignore[arg-type]
    assert latency.limit_us == 3
    assert low.logger.lines == high.logger.lines == [("info", "cpu latency: CPU latency limit 3 µs held")]
    assert none.logger.lines == []
    for node in (text, huge):  # not the schema's: a warning, and the loop goes on
        assert (
            node.logger.lines and node.logger.lines[0][0] == "warning" and "must be an int" in node.logger.lines[0][1]
        )
    _hold_latency((), latency)  # the runner's stop: no nodes, nothing held
    assert latency.limit_us is None


class _Pollers:
    """What _hold_idle_poll asks of IdlePollers, without starting processes."""

    def __init__(self, refuse: bool = False) -> None:
        self.cpus: tuple[int, ...] = ()
        self.calls: list[str] = []
        self.refuse = refuse

    def hold(self) -> str:
        self.calls.append("hold")
        if self.refuse:
            return "idle polling refused (CPU 0: Invalid argument); idle CPUs as they were"
        self.cpus = (0, 1)
        return "idle polling held on CPU 0, 1"

    def release(self) -> None:
        self.calls.append("release")
        self.cpus = ()


def test_the_process_polls_while_any_node_asks_and_ignores_a_malformed_value() -> None:
    pollers = _Pollers()
    asking, quiet, text, absent = (
        _Node(True, "idle_poll"),
        _Node(False, "idle_poll"),
        _Node("true", "idle_poll"),
        _Node(None, "idle_poll"),
    )
    _hold_idle_poll((quiet, asking, text, absent), pollers)  # type: ignore[arg-type]
    assert pollers.calls == ["hold"] and pollers.cpus == (0, 1)
    assert asking.logger.lines == [("info", "idle poll: idle polling held on CPU 0, 1")]
    assert quiet.logger.lines == absent.logger.lines == []
    assert text.logger.lines and text.logger.lines[0][0] == "warning" and "must be a bool" in text.logger.lines[0][1]
    _hold_idle_poll((), pollers)  # between a reused suite's runs: kept
    assert pollers.calls == ["hold"] and pollers.cpus == (0, 1)
    _hold_idle_poll((quiet, absent), pollers)  # type: ignore[arg-type]  # nobody asks any more: released
    assert pollers.calls == ["hold", "release"] and pollers.cpus == ()
    refused, node = _Pollers(refuse=True), _Node(True, "idle_poll")
    _hold_idle_poll((node,), refused)  # type: ignore[arg-type]
    assert node.logger.lines == [("warning", "idle poll: " + refused.hold())], node.logger.lines
