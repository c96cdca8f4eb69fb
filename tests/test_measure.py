"""Result files carry their provenance."""

import json
from pathlib import Path

from edgenavmamba.measure import latency_stats, round_robin, write_results


def test_results_carry_command_commit_date_and_machine(tmp_path: Path) -> None:
    path = write_results(tmp_path / "r.json", {"benchmark": "demo", "rows": [1]})
    record = json.loads(path.read_text())
    assert {"command", "commit", "date", "machine", "benchmark", "rows"} <= set(record)
    assert record["machine"]["cores"] >= 1


def test_latency_stats_are_ordered() -> None:
    stats = latency_stats(lambda: sum(range(1000)), repeats=20, warmup=2)
    assert 0 < stats["p50_ms"] <= stats["p90_ms"]


def test_round_robin_rotates_the_order_so_each_runner_takes_every_place() -> None:
    calls: list[str] = []
    runners = {name: (lambda name=name: calls.append(name)) for name in "abc"}
    stats = round_robin(runners, repeats=6, warmup=0)
    rounds = [calls[i : i + 3] for i in range(0, len(calls), 3)]
    assert [r[0] for r in rounds] == ["a", "b", "c", "a", "b", "c"]
    assert all(sorted(r) == ["a", "b", "c"] for r in rounds)
    assert {name: s["repeats"] for name, s in stats.items()} == {"a": 6, "b": 6, "c": 6}
