"""Validation mAP against wall-clock minutes of fitting, for any runs under ``runs/``.

    python benchmarks/training_curves.py --runs edge_student recipe_paper \\
        --out benchmarks/results/training_curves.json --plot docs/training_curves.png

Each run's curve comes from its TensorBoard event files (``runs/NAME/version_*/events.*``): the
wall time of every ``val/map50_95`` and ``val/map50`` value, counted from the run's first event and
summed over resumed versions. When a run's ``study_result.json`` (from ``edgenav ablate``) exists,
its final test figure is marked at the end of its curve. The test split
is never read during fit, so only the end point is a test figure.

``--earlier benchmarks/results/training_curves.json`` takes the curve of a run that is no longer
under ``runs/`` (trained on another machine) from that earlier record, and each curve names its
source: ``runs/NAME``, or the run folder and the commit of the record it was first read at.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from edgenavmamba.measure import git_commit, save_figure, short_commit, write_results

RUNS = Path("runs")


def read_curve(folder: Path) -> list[dict]:
    """``[{"epoch", "minutes", "map50", "map50_95"}]`` of one run, over all its versions."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    points: list[dict] = []
    offset = 0.0
    for version in sorted(folder.glob("version_*"), key=lambda p: int(p.name.split("_")[1])):
        if not list(version.glob("events.out.tfevents.*")):
            continue
        events = EventAccumulator(str(version))
        events.Reload()
        tags = events.Tags().get("scalars", [])
        if "val/map50_95" not in tags:
            continue
        start = min(e.wall_time for tag in tags for e in events.Scalars(tag))
        map50 = {e.step: e.value for e in events.Scalars("val/map50")} if "val/map50" in tags else {}
        epochs = {e.step: e.value for e in events.Scalars("epoch")} if "epoch" in tags else {}
        last = offset
        for event in events.Scalars("val/map50_95"):
            last = offset + (event.wall_time - start) / 60
            points.append(
                {
                    "epoch": int(epochs.get(event.step, len(points))),
                    "minutes": round(last, 2),
                    "map50": map50.get(event.step),
                    "map50_95": event.value,
                }
            )
        offset = last
    return points


def final_test(folder: Path) -> dict | None:
    try:
        row = json.loads((folder / "study_result.json").read_text())["row"]
    except (OSError, ValueError, KeyError):
        return None
    return {"split": row.get("split", "val"), "map50": row["map50"], "map50_95": row["map50_95"]}


def earlier_curves(path: Path | None) -> dict[str, dict]:
    """The curves of an earlier record of this script, each naming where it was first read."""
    if path is None:
        return {}
    try:
        record = json.loads(path.read_text())
        commit = short_commit(record["commit"])
        return {name: {"source": f"runs/{name} at commit {commit}", **curve} for name, curve in record["runs"].items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as error:
        raise ValueError(f"{path}: not a training_curves record ({type(error).__name__})") from error


def plot(curves: dict[str, dict], out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(8, 4.5), dpi=120)
    if len(curves) > 10:  # past the default cycle's 10 colours two curves would share one
        axes.set_prop_cycle(color=plt.get_cmap("tab20").colors)
    for name, curve in curves.items():
        points = curve["points"]
        if not points:
            continue
        line = axes.plot([p["minutes"] for p in points], [p["map50_95"] for p in points], marker=".", label=name)[0]
        test = curve.get("final_test")
        if test and test["split"] == "test":
            axes.scatter([points[-1]["minutes"]], [test["map50_95"]], marker="*", s=120, color=line.get_color())
    axes.set_xlabel("wall-clock minutes of fitting (2-core CPU)")
    axes.set_ylabel("val mAP@0.5:0.95 (star: final test)")
    axes.set_title("Detector training: accuracy against wall-clock time")
    axes.grid(alpha=0.3)
    axes.legend(fontsize=8)
    figure.tight_layout()
    return save_figure(figure, out)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", nargs="+", required=True, help="run names under runs/")
    parser.add_argument("--out", type=Path, default=RUNS / "training_curves.json")
    parser.add_argument("--plot", type=Path, default=None)
    parser.add_argument("--earlier", type=Path, help="an earlier record: the curves of runs no longer under runs/")
    args = parser.parse_args()
    commit = git_commit()  # the code measured, whatever lands while it runs
    try:
        earlier = earlier_curves(args.earlier)
    except ValueError as error:
        print(f"training_curves: error: {error}", file=sys.stderr)
        return 2
    curves = {}
    for name in args.runs:
        folder = RUNS / name
        if folder.is_dir():
            curves[name] = {"source": f"runs/{name}", "points": read_curve(folder), "final_test": final_test(folder)}
        elif name in earlier:
            curves[name] = earlier[name]
        else:
            hint = f", nor in {args.earlier}" if args.earlier else "; --earlier RECORD takes it from an earlier record"
            print(f"training_curves: error: {folder}: no such run{hint}", file=sys.stderr)
            return 2
    write_results(args.out, {"benchmark": "training_curves", "runs": curves}, commit=commit)
    print(f"wrote {args.out}")
    if args.plot:
        print(f"wrote {plot(curves, args.plot)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
