"""Regenerate the tables of README.md and docs/*.md from benchmarks/results/*.json.

    python benchmarks/render_readme.py          # rewrite the tables in every target file
    python benchmarks/render_readme.py --check  # exit 1 if any target file is out of date

Each table sits between ``<!-- BEGIN name -->`` and ``<!-- END name -->`` markers, in whichever
target file shows it (``TARGETS``); every table in ``TABLES`` appears in at least one of them.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import statistics
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from edgenavmamba.ablate import load_study
from edgenavmamba.errors import EdgeNavError
from edgenavmamba.measure import short_commit

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
README = ROOT / "README.md"
DOCS = ROOT / "docs"
#: The files whose marker tables are rendered: the README (one table per topic) and the reports.
TARGETS = (
    README,
    DOCS / "edge.md",
    DOCS / "ablations.md",
    DOCS / "scan.md",
    DOCS / "navigation.md",
)


def _load(name: str) -> dict | None:
    path = RESULTS / f"{name}.json"
    return json.loads(path.read_text()) if path.exists() else None


def _provenance(record: dict) -> str:
    machine = record["machine"]
    commit = short_commit(record["commit"])
    return (
        f"\n_From `{record['command']}` at commit `{commit}` on {record['date'][:10]}, "
        f"{machine['cpu']} ({machine['cores']} cores)._\n"
    )


def _study_provenance(record: dict) -> str:
    """A study table's provenance: the file's (its last ``edgenav ablate``, and which rows'
    latencies it timed side by side) and, for rows trained and measured by earlier invocations, their
    commits and dates (each row's full command is in its ``provenance``)."""
    here = record["machine"]
    earlier: dict[str, list[str]] = {}
    for row in record["rows"]:
        source = row.get("provenance")
        if not source or (source["commit"], source["command"]) == (record["commit"], record["command"]):
            continue
        machine = source["machine"]
        where = "" if machine["cpu"] == here["cpu"] else f", {machine['cpu']} ({machine['cores']} cores)"
        if row.get("precision", record.get("precision")) != record.get("precision"):
            where += f", {row['precision']}"
        earlier.setdefault(f"`{short_commit(source['commit'])}` ({source['date'][:10]}{where})", []).append(row["name"])
    if not earlier:
        return _provenance(record)
    made = "; ".join(f"{', '.join(f'`{name}`' for name in names)} at {when}" for when, names in earlier.items())
    timed = [r["name"] for r in record["rows"] if not r.get("latency_timing", "").startswith("an earlier run")]
    if len(timed) == len(record["rows"]):
        latency = "it timed every row's latency side by side"
    elif timed:
        names = ", ".join(f"`{n}`" for n in timed)
        together = " side by side" if len(timed) > 1 else ""
        latency = f"it timed the latency of {names}{together}; the other rows keep an earlier run's"
    else:
        latency = "every row keeps the latency an earlier run timed"
    return (
        _provenance(record).rstrip("._\n")
        + f"; {latency}._\n"
        + f"\n_Rows from earlier runs of the study (the command is in each row's `provenance`): {made}._\n"
    )


def _not_trained_note(record: dict, quote: bool = True) -> str:
    """The study's runs without a row: from its file as it stands, so runs added after the record count."""
    names = {row["name"] for row in record["rows"]}
    try:
        study, _ = load_study(ROOT / record["study"])
        missing = [r.name for r in study.runs if r.name not in names]
    except (KeyError, EdgeNavError):  # an older record, or a study file since removed
        missing = record.get("not_trained") or []
    if not missing:
        return ""
    return f"\nNot trained yet: {', '.join(f'`{m}`' if quote else m for m in missing)}.\n"


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _models_table(d_states: bool) -> Callable[[], str | None]:
    """The zoo at each variant's default ``d_state`` (the README's), or the student and teacher at
    every ``d_state`` measured (``d_states``)."""

    def table() -> str | None:
        record = _load("models")
        if record is None:
            return None
        rows = []
        for r in record["rows"]:
            wanted = r["name"] in ("edgenavmamba_student", "edgenavmamba_teacher") if d_states else r["default"]
            if not wanted:
                continue
            paper = f"{r['paper_params'] / 1e3:,.0f}k / {r['paper_macs'] / 1e9:.2f} G" if "paper_params" in r else ""
            rows.append(
                [
                    f"`{r['name']}`",
                    *([str(r["d_state"])] if d_states else []),
                    f"{r['params']:,}",
                    f"{r['size_mb']:.2f}",
                    f"{r['macs_no_scan'] / 1e9:.3f}",
                    f"{r['macs_with_scan'] / 1e9:.3f}",
                    paper,
                ]
            )
        header = ["model", *(["d_state"] if d_states else []), "params", "fp32 MB", "GMACs (no scan)"]
        header += ["GMACs (with scan)", "paper"]
        return _table(header, rows) + _provenance(record)

    return table


def latency_table() -> str | None:
    record = _load("latency")
    if record is None:
        return None
    base = next(r for r in record["rows"] if r["model"] == "edgenavmamba_student" and r["default"])
    rows = [
        [
            f"`{r['model']}`",
            str(r["d_state"]),
            str(r["onnx_nodes"]),
            f"{r['onnx_max_abs_diff']:.1e}",
            f"{r['onnxruntime']['p50_ms']:.1f} / {r['onnxruntime']['p90_ms']:.1f}",
            f"{r['onnxruntime']['p50_ms'] / base['onnxruntime']['p50_ms']:.2f}",
            f"{r['torch_eager']['p50_ms']:.1f} / {r['torch_eager']['p90_ms']:.1f}",
        ]
        for r in record["rows"]
    ]
    header = [
        "model",
        "d_state",
        "ONNX nodes",
        "ONNX vs torch max abs diff",
        "onnxruntime p50 / p90 ms",
        "vs student at d_state 1",
        "torch eager p50 / p90 ms",
    ]
    return _table(header, rows) + _provenance(record)


def scan_table() -> str | None:
    record = _load("scan")
    if record is None:
        return None
    rows = [
        [
            str(r["d_state"]),
            f"{r['chunked_forward_ms']['p50_ms']:.1f}",
            f"{r['loop_forward_ms']['p50_ms']:.1f}",
            f"{r['forward_speedup']:.1f}x",
            f"{r['forward_backward_speedup']:.1f}x",
            f"{r['onnx_ms']['p50_ms']:.1f}",
            str(r["onnx_nodes"]),
            f"{r['fp32_max_rel_err_vs_fp64_loop']:.1e}",
        ]
        for r in record["rows"]
    ]
    header = [
        "d_state",
        "chunked fwd ms",
        "loop fwd ms",
        "fwd speed-up",
        "fwd+bwd speed-up",
        "onnxruntime ms",
        "ONNX nodes",
        "fp32 error vs fp64 loop",
    ]
    return _table(header, rows) + _provenance(record)


def fused_scan_table() -> str | None:
    record = _load("fused_scan")
    if record is None:
        return None
    rows = [
        [
            str(r["d_state"]),
            f"{r['chunked_seconds_per_step']:.2f}",
            f"{r['fused_seconds_per_step']:.2f}",
            f"{r['speedup']:.1f}x",
            f"{r['fused_seconds_per_step'] * TRAIN_STEPS_PER_EPOCH / 60:.0f}",
        ]
        for r in record["rows"]
    ]
    epoch = f"fused min/epoch ({TRAIN_STEPS_PER_EPOCH} steps)"
    header = ["d_state", "chunked s/step", "fused s/step", "speed-up", epoch]
    return _table(header, rows) + _provenance(record)


def dataset_table() -> str | None:
    record = _load("dataset")
    if record is None:
        return None
    rows = [
        [str(r["workers"]), str(r["images"]), f"{r['wall_s']:.1f}", f"{r['images_per_s']:.1f}"]
        for r in record["throughput"]
    ]
    text = _table(["workers", "images", "wall s", "images/s"], rows)
    full = record.get("full_set")
    if full:
        images, objects = full["images"], full["objects"]
        counts = ", ".join(f"{n} {sum(split[n] for split in objects.values())}" for n in objects["train"])
        splits = " + ".join(f"{count} {split}" for split, count in images.items())
        text += (
            f"\nThe full set: `{full['command']}` took {full['wall_s']:.0f} s for {splits} images ({counts} objects).\n"
        )
    return text + _provenance(record)


def _boxes_from(detector: str) -> str:
    if detector == "oracle":
        return "oracle (simulator)"
    kind, _, path = detector.partition(":")
    return f"{Path(path).stem.removeprefix('edgenavmamba_')} ({kind.upper() if kind == 'onnx' else kind})"


#: ``benchmarks/nav_variants.py`` runs whose rows share one table: the same held-out episodes at
#: equal timesteps, each file with its own provenance line.
NAV_VARIANTS_FILES = ("nav_variants", "nav_variants_mlp256", "nav_variants_lstm", "nav_variants_curriculum")


def nav_variants_table(names: tuple[str, ...] = NAV_VARIANTS_FILES) -> str | None:
    """Issue 17's table: policy memory, task rules and curricula side by side at equal timesteps
    (oracle, argmax), from ``benchmarks/nav_variants.py`` results files."""
    records = [record for record in map(_load, names) if record is not None]
    if not records:
        return None
    rows = []
    for r in (row for record in records for row in record["rows"]):
        memory = r["memory"]
        kind = {"none": "none", "stack": f"stack of {memory.get('frames')}", "lstm": f"LSTM {memory.get('hidden')}"}
        rows.append(
            [
                r["variant"],
                kind[memory["kind"]],
                "x".join(str(w) for w in r["net_arch"]),
                r["wrong_box_ends"],
                f"{r['timesteps']:,}",
                f"{r['ppo_wall_s'] / 60:.0f} min",
                f"{r['steps_per_s']:.0f}",
                "" if r["training_success_last_100"] is None else f"{100 * r['training_success_last_100']:.0f}%",
                f"**{100 * r['success_rate']:.1f}%** ({r['episodes']})",
                *(_layout_success(r, layout) for layout in ("blocked", "clear")),
                ", ".join(f"{k} {v}" for k, v in r["outcomes"].items()),
            ]
        )
    header = ["variant", "memory", "MLP", "wrong box ends at", "timesteps", "PPO wall time", "steps/s",
              "success, last 100 training episodes", "success, held-out (oracle)", "goal blocked at start",
              "clear", "outcomes"]  # fmt: skip
    return _table(header, rows) + "".join(_provenance(record) for record in records)


def navigation_table() -> str | None:
    """Issue 5's table: per scenario, SB3's training success and held-out success per box provider."""
    record = _load("navigation")
    if record is None:
        return None
    rows = [
        [
            r["scenario"].replace("_", " "),
            _boxes_from(r["detector"]),
            r.get("actions", "argmax"),
            f"{r['timesteps']:,}",
            "" if r.get("ppo_wall_s") is None else f"{r['ppo_wall_s'] / 60:.0f} min",
            "" if r["training_success_last_100"] is None else f"{100 * r['training_success_last_100']:.0f}%",
            f"**{100 * r['success_rate']:.1f}%** ({r['episodes']})",
            *(_layout_success(r, layout) for layout in ("blocked", "clear")),
            f"{r['mean_steps']:.1f}",
            ", ".join(f"{k} {v}" for k, v in r["outcomes"].items()),
        ]
        for r in record["rows"]
    ]
    header = [
        "scenario",
        "boxes from",
        "actions",
        "PPO timesteps",
        "PPO wall time",
        "success, last 100 training episodes",
        "success, held-out episodes",
        "goal blocked at start",
        "clear",
        "mean steps",
        "outcomes",
    ]
    return _table(header, rows) + _provenance(record) + _earlier_training_note(record)


def _earlier_training_note(record: dict) -> str:
    """Where the training columns came from, when a navigation record took them from an earlier one."""
    sources = {
        (s["file"], short_commit(s["commit"]), s["date"][:10])
        for s in (row.get("training_columns_from") for row in record["rows"])
        if s
    }
    return "".join(
        f"\n_The training columns are those of `{file}` at commit `{commit}` ({date}): the PPO run's logs "
        "were not on the machine that played the episodes._\n"
        for file, commit, date in sorted(sources)
    )


def _layout_success(row: dict, layout: str) -> str:
    """Success (episodes) over the ``blocked`` or ``clear`` layouts of a navigation row."""
    tally = row.get("goal_blocked", {}).get(layout)
    if not tally or tally["success_rate"] is None:
        return ""
    return f"{100 * tally['success_rate']:.1f}% ({tally['episodes']})"


def _ap(row: dict, name: str) -> str:
    ap = row["per_class"].get(name)
    return "" if ap is None else f"{ap['ap50']:.3f} / {ap['ap50_95']:.3f}"


def detection_table() -> str | None:
    """Issue 4's table: teacher, KD student and student without KD."""
    record = _load("ablations")
    if record is None:
        return None
    wanted = ("teacher", "student", "student_no_kd")
    rows = [r for name in wanted for r in record["rows"] if r["name"] == name]
    if not rows:
        return None
    classes = sorted({c for r in rows for c in r["per_class"]}, key=["red", "blue", "black"].index)
    body = []
    for r in rows:
        minutes = "" if r["train_seconds"] is None else f"{r['train_seconds'] / 60:.0f}"
        body.append(
            [
                f"{r['name']} (`{r['variant']}`)",
                f"{r['params']:,}",
                f"{r['size_mb']:.2f}",
                f"{r['macs_no_scan'] / 1e9:.3f} / {r['macs_with_scan'] / 1e9:.3f}",
                f"{r['map50']:.3f}",
                f"{r['map50_95']:.3f}",
                *[_ap(r, c) for c in classes],
                f"{r['epochs']} (best {r['best_epoch']})",
                minutes,
            ]
        )
    header = ["model", "params", "fp32 MB", "GMACs (no scan / with scan)", "mAP@0.5", "mAP@0.5:0.95"]
    header += [f"{c} AP@0.5 / 0.5:0.95" for c in classes] + ["epochs", "train min"]
    return _table(header, body) + _provenance(record)


def _recall(row: dict, side: str) -> str:
    found = (row.get("recall_by_side") or {}).get(side) or {}
    return "" if found.get("recall") is None else f"{found['recall']:.2f}"


TRAIN_STEPS_PER_EPOCH = 138  # the default generated set: 4,400 train images at batch 32
SIDES = ("0-16px", "16-32px", "32-64px", ">64px")


def _detector_accuracy_table(name: str) -> Callable[[], str | None]:
    """Each detector on each split it may be scored on: mAP and recall by box side."""
    return lambda: _detector_accuracy_rows(_load(name))


def _detector_accuracy_rows(record: dict | None) -> str | None:
    """A file without a model card (a training run's checkpoint) is named by its path."""
    if record is None:
        return None
    body = [
        [f"{r['label']} (`{r['variant'] or r['weights']}`)", r["split"], f"{r['images']}",
         f"{r['map50']:.3f}", f"{r['map50_95']:.3f}",
         *[_recall(r, side) for side in SIDES]]
        for r in record["rows"]
    ]  # fmt: skip
    header = ["detector", "split", "images", "mAP@0.5", "mAP@0.5:0.95"]
    header += [f"recall {side.replace('px', ' px')}" for side in SIDES]
    return _table(header, body) + _provenance(record)


def edge_student_seeds_table() -> str | None:
    """The edge student's recipe at several seeds: val (the best is the one to ship) and test, with the test
    mean and sample standard deviation over the seeds."""
    record = _load("edge_student_seeds")
    if record is None:
        return None
    by_label: dict[str, dict[str, dict]] = {}
    for row in record["rows"]:
        by_label.setdefault(row["label"], {})[row["split"]] = row
    best = max(by_label, key=lambda label: by_label[label].get("val", {}).get("map50_95", -1.0))
    body = []
    for label, splits in by_label.items():
        val, test = splits.get("val", {}), splits.get("test", {})
        name = label.removesuffix(" (shipped)") + (" (the best on val)" if label == best else "")
        body.append([name, *(f"{r[k]:.3f}" if k in r else "" for r in (val, test) for k in ("map50", "map50_95")),
                     _recall(test, "0-16px"), _recall(test, "16-32px")])  # fmt: skip
    tests = [splits["test"] for splits in by_label.values() if "test" in splits]
    if len(tests) > 1:
        spread = []
        for key in ("map50", "map50_95"):
            values = [t[key] for t in tests]
            spread.append(f"**{_mean_std(values)}**")
        body.append([f"mean ± std of {len(tests)} seeds", "", "", *spread, "", ""])
    header = ["seed", "val mAP@0.5", "val mAP@0.5:0.95", "test mAP@0.5", "test mAP@0.5:0.95"]
    header += ["test recall 0-16 px", "test recall 16-32 px"]
    return _table(header, body) + _provenance(record)


def _mean_std(values: list[float]) -> str:
    """``mean ± sample std`` of seed results, to 3 places."""
    return f"{statistics.mean(values):.3f} ± {statistics.stdev(values):.3f}"


def _seed_spreads(rows: list[dict], columns: int, first_metric: int) -> list[list[str]]:
    """A ``mean ± std`` line for each run measured at several seeds (``NAME``, ``NAME_seedK``)."""
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(re.sub(r"_seed\d+$", "", r["name"]), []).append(r)
    lines = []
    for name, runs in groups.items():
        if len(runs) < 2:
            continue
        line = [f"{name}, mean ± std of {len(runs)} seeds"] + [""] * (columns - 1)
        for offset, key in enumerate(("map50", "map50_95")):
            values = [r[key] for r in runs]
            line[first_metric + offset] = f"**{_mean_std(values)}**"
        lines.append(line)
    return lines


#: The variant and the copy-paste share the recipe studies pin, ``edge_student.yaml``'s when they
#: ran: the rows' base, not a change.
HYBRID = {"model.init_args.model": "edgenavmamba_student_hybrid", "data.init_args.copy_paste": 0.0}


def _recipes_table(name: str, base: dict[str, Any], base_name: str) -> Callable[[], str | None]:
    """A recipe study (``recipes``, ``recipe_leads``): one row per recipe, the same budget, scored
    on the test split. ``base`` holds the overrides every row starts from (the lr a study pins), so
    a row that only pins them changes nothing; ``base_name`` names that recipe."""
    return lambda: _recipes_rows(_load(name), base, base_name)


def _recipes_rows(record: dict | None, base: dict[str, Any], base_name: str) -> str | None:
    if record is None:
        return None
    body = []
    for r in record["rows"]:
        minutes = "" if r["train_seconds"] is None else f"{r['train_seconds'] / 60:.0f}"
        overrides = {k: v for k, v in (r.get("overrides") or {}).items() if base.get(k, object()) != v}
        changes = ", ".join(f"{k.rsplit('.', 1)[-1]}={v}" for k, v in overrides.items())
        dropped = ", ".join(f"no {c}" for c in r.get("without_callbacks") or [])
        body.append(
            [r["name"], "; ".join(x for x in (changes, dropped) if x) or base_name,
             f"{r['map50']:.3f}", f"{r['map50_95']:.3f}", _recall(r, "0-16px"), _recall(r, "16-32px"),
             f"{r['params']:,}", f"{r['latency_ms_p50']:.1f}", f"{r['epochs']}", minutes]
        )  # fmt: skip
    body += _seed_spreads(record["rows"], columns=10, first_metric=2)
    header = ["run", "what changes", f"{record['rows'][0].get('split', 'val')} mAP@0.5", "mAP@0.5:0.95"]
    header += ["recall 0-16 px", "recall 16-32 px", "params", "ONNX ms (1 thread)", "epochs", "train min"]
    return _table(header, body) + _not_trained_note(record) + _study_provenance(record)


KD_TERMS = (("KL", "model.init_args.lambda_kd"), ("features", "model.init_args.lambda_feat"))


#: The no-KD edge students at the KD study's recipe and budget (the leads study's seeds): the
#: hybrid, the edge student when the first KD rows ran, and the no-SSM stride-4 student shipped now.
NO_KD_EDGE_STUDENTS = ("lead_lr_2e-3", "lead_no_ssm_head_stride_4")


def _detector(row: dict) -> str:
    """A row's variant, with the knobs it was built with (a leads row trains the hybrid's variant)."""
    kwargs = row.get("model_kwargs") or {}
    knobs = ", ".join(f"{k}: {json.dumps(v)}" for k, v in kwargs.items())
    return f"`{row['variant']}`" + (f" with `{{{knobs}}}`" if knobs else "")


def _kd_row(row: dict, label: str, terms: str) -> list[str]:
    """One line of the KD table: a study row's test figures, recall by box side and fitting minutes."""
    minutes = "" if row["train_seconds"] is None else f"{row['train_seconds'] / 60:.0f}"
    return [label, _detector(row), terms, f"{row['map50']:.3f}", f"{row['map50_95']:.3f}",
            _recall(row, "0-16px"), _recall(row, "16-32px"), str(row["epochs"]), minutes]  # fmt: skip


def kd_table() -> str | None:
    """KD at convergence (``recipes/kd.yaml``): the teachers and each distilled student on test,
    over the no-KD edge student's seeds at the same recipe and budget (``recipe_leads``)."""
    record = _load("kd")
    if record is None:
        return None
    body = []
    for r in record["rows"]:
        overrides = r.get("overrides") or {}
        distilled = "model.init_args.teacher_checkpoint" in overrides
        terms = " + ".join(term for term, key in KD_TERMS if overrides.get(key) != 0.0) if distilled else "none"
        start = overrides.get("model.init_args.kd_start_epoch", 0)
        if distilled and start >= r["epochs"]:
            terms = "none"  # a KD module whose terms never switch on
        elif distilled and start:
            terms += f" from epoch {start}"
        body.append(_kd_row(r, r["name"], terms))
    # The no-KD edge students at the same recipe and budget, from the leads study.
    leads = (_load("recipe_leads") or {}).get("rows", [])
    found = False
    for base in NO_KD_EDGE_STUDENTS:
        seeds = [r for r in leads if re.fullmatch(rf"{re.escape(base)}(_seed\d+)?", r["name"])]
        found = found or bool(seeds)
        same_seed = next((r for r in seeds if r["name"] == base), None)
        if same_seed is not None:  # the distilled edge students' seed
            body.append(_kd_row(same_seed, f"no KD, the same seed: `{base}`", "none"))
        if len(seeds) > 1:
            spread = [_mean_std([r[k] for r in seeds]) for k in ("map50", "map50_95")]
            body.append([f"no KD: `{base}`, mean ± std of {len(seeds)} seeds", _detector(seeds[0]), "none",
                         *spread, "", "", str(seeds[0]["epochs"]), ""])  # fmt: skip
    header = ["run", "detector", "KD terms", f"{record['rows'][0].get('split', 'val')} mAP@0.5", "mAP@0.5:0.95"]
    header += ["recall 0-16 px", "recall 16-32 px", "epochs", "train min"]
    note = _not_trained_note(record)
    if found:
        note += "\nThe no-KD edge-student rows come from the leads study, `benchmarks/results/recipe_leads.json`.\n"
    return _table(header, body) + note + _study_provenance(record)


def train_speed_table() -> str | None:
    """``benchmarks/train_speed.py``: a training step of each detector, and what distillation adds."""
    record = _load("train_speed")
    if record is None:
        return None
    seconds = {r["run"]: r["seconds_per_step"] for r in record["rows"]}
    batch, size = record.get("batch_size", 32), record.get("image_size", 224)
    # Older records lack train_images; their minutes were taken at another epoch length, so recompute.
    steps = math.ceil(record["train_images"] / batch) if "train_images" in record else TRAIN_STEPS_PER_EPOCH
    rows = []
    for r in record["rows"]:
        plain = seconds.get(r["run"].replace("(KD)", "(no KD)")) if r["run"].endswith("(KD)") else None
        ratio = f"{r['seconds_per_step'] / plain:.2f}x" if plain else ""
        rows.append([r["run"], f"{r['seconds_per_step']:.2f}", f"{r['seconds_per_step'] * steps / 60:.1f}", ratio])
    header = [f"training step (batch {batch}, {size} px)", "s / step", f"min / epoch ({steps} steps)", "KD / no KD"]
    return _table(header, rows) + _provenance(record)


def ablations_table() -> str | None:
    """Issue 7's table: every run of the study, with navigation success."""
    record = _load("ablations")
    if record is None:
        return None
    policy_note, other_policy = _other_policies(record)
    body = []
    for r in record["rows"]:
        nav = r["navigation"]
        mark = " †" if r["name"] in other_policy else ""
        body.append(
            [
                r["name"],
                f"{r['params']:,}",
                f"{r['macs_no_scan'] / 1e9:.3f} / {r['macs_with_scan'] / 1e9:.3f}",
                f"{r['latency_ms_p50']:.1f}",
                f"{r['map50']:.3f}",
                f"{r['map50_95']:.3f}",
                f"{100 * nav['success_rate']:.0f}% ({nav['episodes']}){mark}",
                str(r["epochs"]),
            ]
        )
    header = ["run", "params", "GMACs (no scan / with scan)", "ONNX ms, 1 thread, p50", "mAP@0.5", "mAP@0.5:0.95"]
    header += [f"{record['navigation']['scenario'].replace('_', ' ')} success (episodes)", "epochs"]
    table = _table(header, body) + policy_note
    return table + _not_trained_note(record, quote=False) + _study_provenance(record)


def _other_policies(record: dict) -> tuple[str, set[str]]:
    """A note, and the rows it marks, when some rows navigated with another policy than the rows
    the file's own run measured (a table regenerated a few rows at a time)."""
    made_now = [r for r in record["rows"] if r.get("provenance", {}).get("commit") == record["commit"]]
    policy = {r["name"]: (r.get("navigation") or {}).get("policy") for r in record["rows"]}
    current = {policy[r["name"]] for r in made_now or record["rows"][:1]}
    other = {name: p for name, p in policy.items() if p not in current}
    if not other:
        return "", set()
    earlier = ", ".join(f"`{p}`" for p in sorted(set(other.values())))
    now = ", ".join(f"`{p}`" for p in sorted(current))
    note = f"\n† Navigated with {earlier}, an earlier policy; the other rows with {now}.\n"
    return note, set(other)


def _shipped_table(name: str, prefix: str, shipped_as: str) -> Callable[[], str | None]:
    """A shipped student: its ONNX file against its checkpoint through ``edgenav evaluate``."""

    def table() -> str | None:
        record = _load(name)
        if record is None:
            return None
        rows = []
        for label, key in ((f"ONNX (`{shipped_as}.onnx`)", f"{prefix}_onnx"), ("checkpoint", f"{prefix}_ckpt")):
            result = record[key]
            rows.append([label, f"{result['map50']:.4f}", f"{result['map50_95']:.4f}"])
        delta = record["abs_difference" if prefix == "student" else f"{prefix}_abs_difference"]
        rows.append(["difference", f"{delta['map50']:.4f}", f"{delta['map50_95']:.4f}"])
        verdict = "within" if record["within_tolerance"] else "outside"
        text = _table(["shipped student", "mAP@0.5", "mAP@0.5:0.95"], rows)
        text += f"\nThe difference is {verdict} the ±{record['tolerance']} tolerance.\n"
        return text + _provenance(record)

    return table


def nav_throughput_table() -> str | None:
    record = _load("nav_throughput")
    if record is None:
        return None
    rows = [
        [r["boxes_from"], f"{r['image_size']} px", str(r["workers"]), f"{r['steps_per_s']:.1f}"] for r in record["rows"]
    ]
    return _table(["boxes from", "render size", "workers", "env steps/s"], rows) + _provenance(record)


def ppo_throughput_table() -> str | None:
    record = _load("ppo_throughput")
    if record is None:
        return None
    base = next((r for r in record["rows"] if r["n_envs"] == 8), record["rows"][0])
    rows = []
    for r in record["rows"]:
        rate = r["steps_per_s"]
        rows.append([str(r["n_envs"]), str(r["n_steps"]), f"{r['timesteps']:,}", f"{rate:.0f}",
                     f"{rate / base['steps_per_s']:.2f}"])  # fmt: skip
    header = ["env workers", "n_steps", "timesteps", "PPO steps/s", f"vs {base['n_envs']} workers"]
    return _table(header, rows) + _provenance(record)


def _bench_table(name: str) -> Callable[[], str | None]:
    """The table of one ``edgenav bench`` run (its models timed side by side, round-robin)."""

    def table() -> str | None:
        record = _load(name)
        if record is None:
            return None
        from edgenavmamba.edge.bench import markdown_table

        return markdown_table(record) + _provenance(record)

    return table


def _shipped_accuracy() -> dict[str, dict]:
    """Val mAP of each shipped ONNX file (a detector shipped as a checkpoint: that), by file name, from
    ``benchmarks/ship_weights.py``'s results; where several ships name a file, the newest."""
    records = [json.loads(path.read_text()) for path in RESULTS.glob("shipped_*weights.json")]
    accuracy = {}
    for record in sorted(records, key=lambda r: r.get("date", "")):
        # Within one ship: a checkpoint's figures, over them its shipped (``_stored``) copy's, and
        # over both the ONNX file's. A detector shipped as a checkpoint is timed from its export.
        for suffix in ("_ckpt", "_stored", "_onnx"):
            for key, value in record.items():
                if key.endswith(suffix) and isinstance(value, dict) and "map50" in value:
                    accuracy[Path(value["weights"]).with_suffix(".onnx").name] = value
    return accuracy


def edge_summary_table() -> str | None:
    """The README's model table: each shipped detector's val mAP, and its ``edgenav bench`` figures at
    one thread, fp32 beside int8."""
    record = _load("edge_bench")
    if record is None:
        return None
    entries: list[dict] = []
    for r in record["rows"]:
        if r["threads"] != 1:
            continue
        if r["precision"] == "fp32":
            entries.append({"fp32": r})
        elif entries and "int8" not in entries[-1]:  # an int8 row follows its fp32 row
            if r["file"].startswith(Path(entries[-1]["fp32"]["file"]).stem):
                entries[-1]["int8"] = r
    if not entries:
        return None
    accuracy = _shipped_accuracy()

    def timing(r: dict | None) -> str:
        return "" if r is None else f"{r['latency_ms_p50']:.1f} / {r['latency_ms_p90']:.1f}"

    rows = []
    for entry in entries:
        fp32, int8 = entry["fp32"], entry.get("int8")
        ratio = fp32.get("vs_teacher", {}).get("latency_ms_p50")
        macs = (
            ""
            if fp32["macs_no_scan"] is None
            else f"{fp32['macs_no_scan'] / 1e9:.3f} / {fp32['macs_with_scan'] / 1e9:.3f}"
        )
        result = accuracy.get(fp32["file"])
        rows.append(
            [
                f"`{fp32['file']}`",
                "" if fp32["params"] is None else f"{fp32['params']:,}",
                macs,
                "" if result is None else f"{result['map50']:.3f} / {result['map50_95']:.3f}",
                timing(fp32),
                timing(int8),
                f"{fp32['file_mb']:.2f}" + ("" if int8 is None else f" / {int8['file_mb']:.2f}"),
                "" if ratio is None else f"{ratio:.2f}",
            ]
        )
    header = ["detector", "params", "GMACs (no scan / scan)", "val mAP@0.5 / 0.5:0.95", "fp32 p50 / p90 ms",
              "int8 p50 / p90 ms", "MiB fp32 / int8", "fp32 p50 vs teacher"]  # fmt: skip
    text = _table(header, rows) + _provenance(record)
    return text + (
        "_mAP: `edgenav evaluate` of each file on the val split, from `python benchmarks/ship_weights.py` "
        "(`benchmarks/results/shipped_*weights.json`; the teacher's from its checkpoint)._\n"
    )


def _int8_table(name: str, label: str) -> Callable[[], str | None]:
    """An int8 student against its fp32 ONNX on the val split (``benchmarks/int8_accuracy.py``)."""

    def table() -> str | None:
        record = _load(name)
        if record is None:
            return None
        rows = [
            [r["precision"], f"{r['file_mb']:.2f}", f"{r['map50']:.4f}", f"{r['map50_95']:.4f}"] for r in record["rows"]
        ]
        drop = record["drop"]
        rows.append(["drop (fp32 - int8)", "", f"{drop['map50']:+.4f}", f"{drop['map50_95']:+.4f}"])
        return _table([label, "file MiB", "mAP@0.5", "mAP@0.5:0.95"], rows) + _provenance(record)

    return table


def int8_sensitivity_table() -> str | None:
    """The int8 edge student's drop with one module kept float at a time (``benchmarks/int8_sensitivity.py``)."""
    record = _load("int8_sensitivity")
    if record is None:
        return None
    fp32 = record["fp32"]
    rows = [["fp32", "", "", f"{fp32['map50']:.4f}", f"{fp32['map50_95']:.4f}", ""]]
    for r in record["rows"]:
        kept = "none" if r["kept_float"] is None else f"`{r['kept_float']}`"
        rows.append(["int8", r["calibration"], kept, f"{r['map50']:.4f}", f"{r['map50_95']:.4f}",
                     f"{r['drop_map50_95']:+.4f}"])  # fmt: skip
    header = ["precision", "calibration", "kept float", "mAP@0.5", "mAP@0.5:0.95", "drop mAP@0.5:0.95"]
    return _table(header, rows) + _provenance(record)


TABLES: dict[str, Callable[[], str | None]] = {
    "int8_edge": _int8_table("int8_edge_accuracy", "edge student ONNX"),
    "int8_hybrid": _int8_table("int8_hybrid_accuracy", "hybrid student ONNX"),
    "int8_sensitivity": int8_sensitivity_table,
    "edge": _bench_table("edge_bench"),
    "edge_bench_dfl": _bench_table("edge_bench_dfl"),
    "edge_bench_vs_previous": _bench_table("edge_bench_vs_previous"),  # the edge student against the file before it
    "edge_summary": edge_summary_table,  # the README's: one thread, fp32 beside int8
    "edge_variants": _bench_table("edge_variants_bench"),  # the paper's student against the strided ones
    "nav_throughput": nav_throughput_table,
    "ppo_throughput": ppo_throughput_table,
    "shipped_edge": _shipped_table("shipped_edge_weights", "edge_student", "edgenavmamba_student_dfl"),
    "shipped_hybrid": _shipped_table("shipped_hybrid_weights", "hybrid_student", "edgenavmamba_student_hybrid"),
    "detection": detection_table,
    "detector_accuracy": _detector_accuracy_table("detector_accuracy"),
    "detector_accuracy_seed7": _detector_accuracy_table("detector_accuracy_seed7"),
    "detector_accuracy_seed7_shipped": _detector_accuracy_table("detector_accuracy_seed7_shipped"),
    "detector_accuracy_seed7_dfl": _detector_accuracy_table("detector_accuracy_seed7_dfl"),
    "detector_accuracy_seed7_teacher": _detector_accuracy_table("detector_accuracy_seed7_teacher"),
    "recipes": _recipes_table("recipes", {**HYBRID, "model.init_args.lr": 1e-3}, "the hybrid at lr 1e-3"),
    "recipe_leads": _recipes_table("recipe_leads", {**HYBRID, "model.init_args.lr": 2e-3}, "the hybrid at lr 2e-3"),
    "edge_student_seeds": edge_student_seeds_table,
    "kd": kd_table,
    "train_speed": train_speed_table,
    "ablations": ablations_table,
    "navigation": navigation_table,
    "nav_variants": nav_variants_table,
    "models": _models_table(d_states=False),
    "models_d_state": _models_table(d_states=True),
    "latency": latency_table,
    "scan": scan_table,
    "fused_scan": fused_scan_table,
    "dataset": dataset_table,
}


def render(text: str) -> str:
    for name, make in TABLES.items():
        body = make()
        if body is None:
            continue
        pattern = re.compile(rf"(<!-- BEGIN {name} -->\n).*?(<!-- END {name} -->)", re.S)
        text = pattern.sub(lambda m, body=body: m.group(1) + body + m.group(2), text)
    return text


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if a target file is not up to date")
    args = parser.parse_args()
    stale = []
    for path in TARGETS:
        current = path.read_text()
        updated = render(current)
        if updated == current:
            continue
        stale.append(path.relative_to(ROOT).as_posix())
        if not args.check:
            path.write_text(updated)
            print(f"updated {path.relative_to(ROOT).as_posix()}")
    if args.check and stale:
        print(f"tables out of date in {', '.join(stale)}: run python benchmarks/render_readme.py", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
