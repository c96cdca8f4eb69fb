"""Result files carry their provenance."""

import json
from pathlib import Path

from edgenavmamba.measure import latency_stats, write_results


def test_results_carry_command_commit_date_and_machine(tmp_path: Path) -> None:
    path = write_results(tmp_path / "r.json", {"benchmark": "demo", "rows": [1]})
    record = json.loads(path.read_text())
    assert {"command", "commit", "date", "machine", "benchmark", "rows"} <= set(record)
    assert record["machine"]["cores"] >= 1


def test_latency_stats_are_ordered() -> None:
    stats = latency_stats(lambda: sum(range(1000)), repeats=20, warmup=2)
    assert 0 < stats["p50_ms"] <= stats["p90_ms"]
