"""BENCHMARKS.md shows what `dcreact bench` prints of the run it names: its tables are the report of docs/bench.json."""

from __future__ import annotations

import json
import re
from pathlib import Path

from dcreact_ros.bench_report import comparison, markdown_report

ROOT = Path(__file__).resolve().parents[2]
BENCHMARKS = (ROOT / "BENCHMARKS.md").read_text()


def _document(path: str) -> dict:
    return json.loads((ROOT / path).read_text())


def test_the_tables_of_the_headline_run_are_its_report() -> None:
    """Every block of ``dcreact bench --markdown docs/bench.json`` (the targets table, each histogram with its title,
    the CPU and layout tables) is in BENCHMARKS.md as printed, its lines together and in order, and the run's time
    heads the document."""
    document = _document("docs/bench.json")
    blocks = [block.strip() for block in markdown_report(document).split("\n\n") if block.strip()]
    assert len(blocks) > 10  # the targets table, titles and tables of the histograms, CPU, layouts
    missing = [block for block in blocks if block not in BENCHMARKS]
    assert not missing, missing[:2]
    assert f"measured at {document['measured_at']}" in BENCHMARKS


def test_the_table_of_full_runs_is_the_comparison_it_names() -> None:
    """The full-runs table is ``dcreact bench --compare`` of the files its command names, in that order."""
    command = re.search(r"`dcreact bench --compare\s+((?:\S+=docs/\S+\.json\s*)+)`", BENCHMARKS)
    assert command, "BENCHMARKS.md names the --compare command of its full-runs table"
    documents = [label_path.split("=", 1) for label_path in command.group(1).split()]
    assert documents[-1][1] == "docs/bench.json", "the headline run is the last column"
    table = comparison([(label, _document(path)) for label, path in documents])
    assert table in BENCHMARKS
