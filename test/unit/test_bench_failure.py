"""A bench section that fails, or a Ctrl-C, loses nothing measured before it: the partial document is written
with the section and the reason, the runs' logs stay, and ``dcreact bench`` exits with 1."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from dcreact_ros import bench
from dcreact_ros.bench import BenchConfig, BenchError, run_bench
from dcreact_ros.cli.main import main

FLOOR = "the floor: JointState round trips between two processes"


def _config(work: Path) -> BenchConfig:
    return BenchConfig(law_calls=50, work_dir=work)


def _failing_floors(fault: BaseException):
    """The floors' section as far as its start: announced, a log written, then the fault."""

    def floors(config: BenchConfig, work: Path, progress) -> None:
        progress(f"{FLOOR} ...")
        (work / "floor.log").write_text("what the section's processes said\n")
        raise fault

    return floors


@pytest.mark.parametrize("fault", [RuntimeError("no answer to ping 1 within 5 s"), KeyboardInterrupt()])
def test_a_failed_section_keeps_what_came_before(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, fault: BaseException
) -> None:
    monkeypatch.setattr(bench, "_floors_and_lockstep", _failing_floors(fault))
    lines: list[str] = []
    with pytest.raises(BenchError) as caught:
        run_bench(_config(tmp_path / "work"), progress=lines.append)
    partial = caught.value.partial
    assert set(partial["control_law_us"]) == {"projected", "unprojected", "projected_exact"}
    assert partial["observer_us"]["median"] > 0
    assert partial["failed"] == {
        "section": FLOOR,
        "error": f"{type(fault).__name__}: {fault}",
        "work_dir": str(tmp_path / "work"),
    }
    assert (tmp_path / "work" / "floor.log").exists()
    assert "floor" not in partial and "measured_at" in partial
    assert lines == ["control laws and observer ...", f"{FLOOR} ..."]


def test_the_command_writes_the_partial_document_and_exits_with_1(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(bench, "_floors_and_lockstep", _failing_floors(RuntimeError("the echo did not come up")))
    monkeypatch.setattr(bench.BenchConfig, "quick", classmethod(lambda cls: _config(tmp_path / "work")))
    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--out", str(out), "--cpu-latency-us", "-1"]) == 1
    document = json.loads(out.read_text())
    assert document["failed"]["section"] == FLOOR
    assert document["control_law_us"]["projected"]["median"] > 0
    err = capsys.readouterr().err
    assert f"failed in '{FLOOR}'" in err and str(out) in err and str(tmp_path / "work") in err
    # No report of a failed run.
    assert main(["bench", "--markdown", str(out)]) != 0
    assert "is of a bench run that failed" in capsys.readouterr().err
