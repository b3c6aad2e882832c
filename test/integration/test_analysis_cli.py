"""``dcreact analyze``: outputs, defaults, overlays, one-line errors, and the installed command.

(That the analysis imports no ROS is checked once, in test/unit/test_layers.py.)
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from helpers.bags import WALL_NS, SyntheticRun, assert_metrics_equal, synthetic_run, write_synthetic_bag
from helpers.ros import BIN
from rclpy.serialization import serialize_message
from std_msgs.msg import String

from dcreact_ros.analysis.data import load_run
from dcreact_ros.analysis.figures import FIGURE_FILES
from dcreact_ros.analysis.metrics import compute_metrics
from dcreact_ros.bag import BagWriter
from dcreact_ros.cli.main import main
from dcreact_ros.core.model import RobotModel


@pytest.fixture(scope="module")
def synthetic(model: RobotModel) -> SyntheticRun:
    return synthetic_run(model)


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory, synthetic: SyntheticRun) -> Path:
    path = tmp_path_factory.mktemp("one") / "exact_bag"
    write_synthetic_bag(path, synthetic)
    return path


def test_analyze_one_bag_writes_everything_next_to_it(
    tmp_path: Path, synthetic: SyntheticRun, model: RobotModel, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = tmp_path / "sec4_exact"
    write_synthetic_bag(bag, synthetic)
    assert main(["analyze", str(bag)]) == 0
    out = bag / "analysis"
    captured = capsys.readouterr()
    lines = captured.out.strip().splitlines()
    assert len(lines) == 2 and lines[0].startswith("sec4_exact: projected_exact: travel 0.07")
    assert "off-axis" in lines[0] and "350 cycles, 2 late" in lines[0] and str(out) in lines[1]
    assert "sec4_exact: 350 states loaded" in captured.err
    document = json.loads((out / "metrics.json").read_text())
    assert document["scenario"] == "sec4_exact" and len(document["runs"]) == 1
    assert_metrics_equal(document["runs"][0], compute_metrics(load_run(bag), model))
    extras = json.loads((out / "extras.json").read_text())
    assert extras["runs"][0]["run"] == "sec4_exact" and extras["runs"][0]["accel_window_samples"] == 5
    for name in FIGURE_FILES:
        assert (out / name).read_bytes()[:4] == b"\x89PNG"
    report = (out / "report.md").read_text()
    assert report.startswith("# Analysis: sec4_exact")
    drift_mm = ", ".join(f"{v * 1e3:.3g}" for v in document["runs"][0]["off_axis_max_m"])
    assert f"| {drift_mm} |" in report  # off-axis in mm
    for name in FIGURE_FILES:
        assert f"]({name})" in report
    assert "mean acceleration over 5 sampling periods" in report and "window 0.1–0.349 s" in report
    # The bag itself is still a bag (the analysis directory is ignored by readers).
    assert load_run(bag).t.size == 350


def test_several_bags_are_overlaid_into_their_common_parent(
    tmp_path: Path, synthetic: SyntheticRun, capsys: pytest.CaptureFixture[str]
) -> None:
    root = tmp_path / "sim_sec4"
    for strategy in ("projected", "unprojected"):
        reaction = dict(synthetic.reactions[0], strategy=strategy)
        write_synthetic_bag(root / strategy / "bag", SyntheticRun(**{**vars(synthetic), "reactions": [reaction]}))
    bags = [str(root / s / "bag") for s in ("projected", "unprojected")]
    assert main(["analyze", *bags]) == 0
    document = json.loads((root / "analysis" / "metrics.json").read_text())
    assert document["scenario"] == "sim_sec4"
    assert [r["strategy"] for r in document["runs"]] == ["projected", "unprojected"]
    assert len(capsys.readouterr().out.strip().splitlines()) == 3
    assert main(["analyze", *bags, "--out", str(tmp_path / "elsewhere"), "--scenario", "exp1"]) == 0
    assert json.loads((tmp_path / "elsewhere" / "metrics.json").read_text())["scenario"] == "exp1"


def test_direction_frame_and_thresholds_options(tmp_path: Path, bag: Path, model: RobotModel) -> None:
    out = tmp_path / "out"
    args = ["analyze", str(bag), "--out", str(out), "--direction", "-1,0,0", "--frame", "lwr_flange"]
    assert main([*args, "--thresholds", "5,5,2,2,1,1,1", "--accel-window", "3", "--time-range", "0,0.3"]) == 0
    run = json.loads((out / "metrics.json").read_text())["runs"][0]
    expected = compute_metrics(load_run(bag), model, direction=[-1.0, 0.0, 0.0], frame="lwr_flange", window=3)
    assert_metrics_equal(run, expected)
    extras = json.loads((out / "extras.json").read_text())["runs"][0]
    assert extras["thresholds_nm"] == [5, 5, 2, 2, 1, 1, 1] and extras["thresholds_source"] == "given"
    assert extras["basis_source"] == "given" and extras["accel_window_samples"] == 3


def _error(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("dcreact analyze: error: ")
    return err


def test_bad_input_is_one_line_and_exit_code_2(tmp_path: Path, bag: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert "does not exist" in _error(capsys, ["analyze", str(tmp_path / "nope")])
    (tmp_path / "file").write_text("x")
    assert "not a bag directory" in _error(capsys, ["analyze", str(tmp_path / "file")])
    (tmp_path / "plain").mkdir()
    assert "no metadata.yaml" in _error(capsys, ["analyze", str(tmp_path / "plain")])
    with BagWriter(tmp_path / "nostates") as writer:
        topic = writer.add_topic("/controller/state", "std_msgs/msg/String")
        writer.write(topic, serialize_message(String(data="HOLD")), WALL_NS)
    assert "no /joint_states" in _error(capsys, ["analyze", str(tmp_path / "nostates")])
    out = ["--out", str(tmp_path / "o")]
    for direction in ("1,0", "a,b,c", "1,0,nan"):
        assert "--direction must be 3" in _error(capsys, ["analyze", str(bag), *out, "--direction", direction])
    assert "must not be zero" in _error(capsys, ["analyze", str(bag), *out, "--direction", "0,0,0"])
    assert "--frame needs --direction" in _error(capsys, ["analyze", str(bag), *out, "--frame", "lwr_flange"])
    err = _error(capsys, ["analyze", str(bag), *out, "--direction", "1,0,0", "--frame", "tool0"])
    assert "tool0" in err
    assert "--thresholds" in _error(capsys, ["analyze", str(bag), *out, "--thresholds", "9,9,4"])
    assert "--accel-window" in _error(capsys, ["analyze", str(bag), *out, "--accel-window", "4"])
    assert "no index 3" in _error(capsys, ["analyze", str(bag), *out, "--reaction", "3"])
    assert "--time-range must be 2" in _error(capsys, ["analyze", str(bag), *out, "--time-range", "0.1"])
    assert "T0 < T1" in _error(capsys, ["analyze", str(bag), *out, "--time-range", "0.3,0.1"])
    assert not (tmp_path / "o").exists()  # nothing written for bad input


def test_help_lists_analyze(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "analyze" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["analyze", "--help"])
    text = capsys.readouterr().out
    for option in ("--out", "--scenario", "--direction", "--frame", "--thresholds"):
        assert option in text


def test_installed_command_analyzes_a_bag(tmp_path: Path, bag: Path) -> None:
    """The installed ``dcreact`` console script analyses a bag (exit 0, report written)."""
    out = subprocess.run(
        [str(BIN / "dcreact"), "analyze", str(bag), "--out", str(tmp_path / "cmd")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "cmd" / "report.md").is_file()
