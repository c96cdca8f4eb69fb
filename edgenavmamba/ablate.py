"""Ablation studies: train every variant on the same data and seeds, evaluate each, tabulate.

``edgenav ablate --config ablations/study.yaml`` runs the study's ``edgenav fit`` commands one after
another (each resumes from its ``last.ckpt``; a run with all its epochs is skipped), then measures
every finished run the same way:

* params, fp32 size, MACs without and with the scan;
* mAP@0.5 and mAP@0.5:0.95 (and per class) of ``best.ckpt`` on the data's val split;
* onnxruntime latency, one thread, p50, of the exported best model (all runs timed round-robin in
  one process, so their ratios are comparable);
* goal-navigation success with that detector in the loop: the same policy, the same episode seeds.

Measurements are cached beside each run (``study_result.json``, keyed by the checkpoint), so a
re-run only measures what changed. Each row keeps the provenance (command, commit, date, machine)
of the invocation that trained and measured it, so a table grown run by run over several sessions
says where each row came from; the file's own provenance is that of its last invocation, which
also re-timed the latency of every row whose run folder is on its machine. The table goes to
``runs/ablate/ablations.json`` (the project's ``benchmarks/results/ablations.json`` only when
``--out`` names it).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from edgenavmamba.errors import EdgeNavError
from edgenavmamba.strict_yaml import build_dataclass, load_yaml_file


@dataclass
class StudyRun:
    """One ``edgenav fit``: its name (also its folder, ``runs/NAME``), configs and what it changes.

    ``overrides`` maps config keys to values (``{"model.init_args.lr": 1.0e-4}``); ``args`` are
    extra command-line arguments. The runner writes the loggers' names and the checkpoint and
    export folders itself (``runs/NAME/run.yaml``), so a run never types its own paths. ``seeds``
    repeats the run once per seed, as ``NAME_seedK`` (seed 0 keeps the bare name).
    """

    name: str
    configs: list[str]
    args: list[str] = field(default_factory=list)
    overrides: dict[str, Any] = field(default_factory=dict)
    without_callbacks: list[str] = field(default_factory=list)  # class names, e.g. [WarmupEMA]
    seeds: list[int] = field(default_factory=list)
    max_epochs: int | None = None  # default: the study's


@dataclass
class NavigationEval:
    scenario: str = "three_boxes"
    policy: str | None = None  # default: the shipped policy for the scenario
    episodes: int = 100
    seed: int = 100_000
    workers: int = 2  # episode processes; the result is the same for any number


@dataclass
class StudyConfig:
    """A study file (``configs/ablations/study.yaml``); unknown keys are errors."""

    data: str = "data/shapes"
    max_epochs: int = 30
    precision: str = "32-true"
    image_size: int = 224
    latency_repeats: int = 50
    split: str = "val"  # the split every row is scored on; a recipe study reports on "test"
    navigate: bool = True  # measure goal-navigation success with each detector in the loop
    navigation: NavigationEval = field(default_factory=NavigationEval)
    runs: list[StudyRun] = field(default_factory=list)


def load_study(path: str | Path) -> tuple[StudyConfig, Path]:
    """The study and the file it came from (a path, or a shipped config by name)."""
    values, path = load_yaml_file(path)
    runs = values.pop("runs", None)
    if not isinstance(runs, list) or not runs:
        raise EdgeNavError(f"{path}: 'runs' must be a non-empty list of {{name, configs, args}}")
    study = build_dataclass(StudyConfig, values, str(path))
    for index, run in enumerate(runs):
        where = f"{path}: runs[{index}]"
        if not isinstance(run, dict) or "name" not in run or "configs" not in run:
            raise EdgeNavError(f"{where}: each run needs a name and a list of configs")
        study.runs.extend(expand_seeds(build_dataclass(StudyRun, run, where)))
    names = [r.name for r in study.runs]
    if len(set(names)) != len(names):
        raise EdgeNavError(f"{path}: run names must be unique, got {names}")
    return study, path


def expand_seeds(run: StudyRun) -> list[StudyRun]:
    """One run per seed (``NAME``, ``NAME_seed1``, ...), each seeding the trainer and the loader."""
    if not run.seeds:
        return [run]
    runs = []
    for seed in run.seeds:
        name = run.name if seed == 0 else f"{run.name}_seed{seed}"
        overrides = {**run.overrides, "seed_everything": seed, "data.init_args.seed": seed}
        runs.append(replace(run, name=name, overrides=overrides, seeds=[]))
    return runs


# --------------------------------------------------------------------------------------------
# Training
# --------------------------------------------------------------------------------------------
RUNS = Path("runs")  # where the shipped configs' loggers and checkpoints write
#: Callbacks that write files, and their folder under runs/NAME when a config gives none.
FOLDER_CALLBACKS = {"ModelCheckpoint": "checkpoints", "ExportCallback": "export"}


def run_overlay(run: StudyRun) -> dict:
    """The run's loggers and callbacks, from its configs, with every name and folder made its own:
    loggers write to ``runs/NAME``, and a callback's ``dirpath`` ``runs/X/sub`` becomes
    ``runs/NAME/sub``. Callbacks named in ``without_callbacks`` are left out."""
    from edgenavmamba.cli import resolve_config

    trainer: dict[str, Any] = {}
    for config in run.configs:
        values, path = load_yaml_file(resolve_config(config))
        for key in ("logger", "callbacks"):
            if key in (values.get("trainer") or {}):
                entries = values["trainer"][key]
                entries = [entries] if isinstance(entries, dict) else entries
                if not isinstance(entries, list) or not all(isinstance(e, dict) and "class_path" in e for e in entries):
                    raise EdgeNavError(
                        f"{path}: trainer.{key} must be a list of {{class_path, init_args}} for a study run "
                        "(the runner names each run's loggers and folders)"
                    )
                trainer[key] = entries
    if run.without_callbacks:
        callbacks = trainer.get("callbacks") or []
        names = {str(c["class_path"]).rsplit(".", 1)[-1] for c in callbacks}
        missing = sorted(set(run.without_callbacks) - names)
        if missing:
            raise EdgeNavError(f"{run.name}: without_callbacks {missing} are not among its callbacks {sorted(names)}")
        trainer["callbacks"] = [
            c for c in callbacks if str(c["class_path"]).rsplit(".", 1)[-1] not in run.without_callbacks
        ]
    folder = RUNS / run.name
    for entry in trainer.get("logger") or []:
        entry.setdefault("init_args", {}).update(save_dir=str(RUNS), name=run.name)
    for entry in trainer.get("callbacks") or []:
        init_args = entry.setdefault("init_args", {})
        kind = str(entry["class_path"]).rsplit(".", 1)[-1]
        if init_args.get("dirpath") or kind in FOLDER_CALLBACKS:
            init_args["dirpath"] = str(
                folder / (Path(init_args["dirpath"]).name if init_args.get("dirpath") else FOLDER_CALLBACKS[kind])
            )
    return {"trainer": trainer} if trainer else {}


def override_arguments(overrides: dict[str, Any]) -> list[str]:
    """``--key value`` pairs; lists and mappings as JSON, booleans as true / false."""
    args = []
    for key, value in overrides.items():
        text = value if isinstance(value, str) else json.dumps(value)
        args += [f"--{key}", text]
    return args


def run_dir(study: StudyConfig, run: StudyRun) -> Path:
    return RUNS / run.name


def _load_checkpoint(path: Path) -> dict:
    from edgenavmamba.training.module import CheckpointError, load_checkpoint_file

    try:
        state = load_checkpoint_file(path)
        int(state["epoch"])
    except CheckpointError:  # it holds pickled objects: refused, never unpickled
        raise
    except Exception as error:  # a corrupt file fails in many ways inside torch.load
        raise EdgeNavError(f"{path}: not a readable Lightning checkpoint ({type(error).__name__}); delete it "
                           "to train that run again") from error  # fmt: skip
    return state


def epochs_done(checkpoint: Path) -> int:
    """Epochs a ``last.ckpt`` holds (0 when there is none)."""
    if not checkpoint.is_file():
        return 0
    return int(_load_checkpoint(checkpoint)["epoch"]) + 1


def max_epochs(study: StudyConfig, run: StudyRun) -> int:
    return run.max_epochs or study.max_epochs


def fit_arguments(study: StudyConfig, run: StudyRun) -> list[str]:
    """The ``edgenav fit`` arguments of one run, resuming from its ``last.ckpt`` if there is one."""
    import yaml

    args = ["fit"]
    for config in run.configs:
        args += ["--config", config]
    overlay = run_overlay(run)
    if overlay:
        path = run_dir(study, run) / "run.yaml"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("# Written by edgenav ablate: this run's names and folders.\n" + yaml.safe_dump(overlay))
        args += ["--config", str(path)]
    args += ["--trainer.max_epochs", str(max_epochs(study, run)), "--trainer.precision", study.precision]
    args += ["--data.init_args.data", study.data, *override_arguments(run.overrides), *run.args]
    last = run_dir(study, run) / "checkpoints" / "last.ckpt"
    if last.is_file():
        args += ["--ckpt_path", str(last)]
    return args


def row_record(run: StudyRun) -> dict[str, Any]:
    """What a run trains with, beyond its epochs: kept in ``runs/NAME/row.yaml``."""
    return {"configs": run.configs, "overrides": run.overrides, "without_callbacks": run.without_callbacks,
            "args": run.args}  # fmt: skip


def check_run_folder(study: StudyConfig, run: StudyRun) -> None:
    """Refuse to resume (or to score as done) a folder another command or other settings trained.

    ``runs/edge_student`` is also where a plain ``edgenav fit --config edge_student.yaml`` writes,
    and a study row's settings may change after it ran; either would give a row a wrong result.
    """
    import yaml

    folder = run_dir(study, run)
    record_file = folder / "row.yaml"
    if (folder / "checkpoints" / "last.ckpt").is_file():
        if record_file.is_file():
            if yaml.safe_load(record_file.read_text()) != row_record(run):
                raise EdgeNavError(f"{folder}: trained with other settings than row {run.name} (see {record_file}); "
                                   "move the folder away to train the row afresh")  # fmt: skip
        elif not (folder / "run.yaml").is_file():  # run.yaml: the runner's overlay, in older folders too
            raise EdgeNavError(f"{folder}/checkpoints/last.ckpt was not trained by study row {run.name} "
                               "(e.g. a plain edgenav fit); move the folder away to train the row")  # fmt: skip
    folder.mkdir(parents=True, exist_ok=True)
    header = "# Written by edgenav ablate: what this run trains with.\n"
    record_file.write_text(header + yaml.safe_dump(row_record(run)))


def train_run(study: StudyConfig, run: StudyRun) -> bool:
    """Train (or resume) one run in a child process; False when it was already finished."""
    folder = run_dir(study, run)
    check_run_folder(study, run)
    if epochs_done(folder / "checkpoints" / "last.ckpt") >= max_epochs(study, run):
        return False
    args = fit_arguments(study, run)
    log = folder / "fit.log"
    print(f"[{run.name}] edgenav {' '.join(args)}  (log: {log})", flush=True)
    with log.open("a") as out:
        out.write(f"\n$ edgenav {' '.join(args)}\n")
        out.flush()
        code = subprocess.call([sys.executable, "-m", "edgenavmamba.cli", *args], stdout=out, stderr=out)
    if code != 0:
        raise EdgeNavError(f"{run.name}: edgenav fit exited with {code}; see {log}")
    if not (folder / "checkpoints" / "best.ckpt").is_file():
        raise EdgeNavError(
            f"{run.name}: no {folder}/checkpoints/best.ckpt after fit; its overlay's ModelCheckpoint "
            f"must write to {folder}/checkpoints"
        )
    return True


# --------------------------------------------------------------------------------------------
# Measuring
# --------------------------------------------------------------------------------------------
def training_time(folder: Path) -> float | None:
    """Seconds of fitting (training + validation) from the ``Timer`` callback's state in
    ``last.ckpt``; for runs without it, the span of their TensorBoard event files."""
    last = folder / "checkpoints" / "last.ckpt"
    if last.is_file():
        callbacks = _load_checkpoint(last).get("callbacks", {})
        for key, state in callbacks.items():
            if key.startswith("Timer"):
                elapsed = state["time_elapsed"]
                return float(elapsed.get("train", 0.0) + elapsed.get("validate", 0.0))
    total = 0.0
    for events in folder.glob("version_*/events.out.tfevents.*"):
        from tensorboard.backend.event_processing.event_file_loader import EventFileLoader

        times = [event.wall_time for event in EventFileLoader(str(events)).Load()]
        if len(times) > 1:
            total += times[-1] - times[0]
    return total or None


def training_record(folder: Path) -> dict:
    """The run's epochs and fitting seconds, from its ``last.ckpt``: read afresh on every call."""
    return {"epochs": epochs_done(folder / "checkpoints" / "last.ckpt"), "train_seconds": training_time(folder)}


def measure_run(study: StudyConfig, run: StudyRun, made_by: dict | None = None) -> dict:
    """Every figure of one finished run (cached in ``runs/NAME/study_result.json``).

    A row measured now records ``made_by`` (this invocation's provenance) as its ``provenance``;
    a cached row keeps the provenance it was measured with."""
    from edgenavmamba.evaluate import evaluate
    from edgenavmamba.measure import write_json_atomic
    from edgenavmamba.models.profile import profile_model
    from edgenavmamba.training.callbacks import export_checkpoint
    from edgenavmamba.training.module import load_detector_checkpoint

    folder = run_dir(study, run)
    image_size = study.image_size
    best = folder / "checkpoints" / "best.ckpt"
    key = {"checkpoint": str(best), **_file_identity(best), "data": study.data}
    episodes = {k: v for k, v in asdict(study.navigation).items() if k != "workers"}
    key.update(image_size=image_size, latency_repeats=study.latency_repeats, split=study.split)
    key.update(navigation=episodes if study.navigate else None)
    policy = navigation_policy(study.navigation) if study.navigate else None
    nav_key = {"policy": str(policy), **_file_identity(policy)} if policy else None
    cache = folder / "study_result.json"
    try:
        cached = json.loads(cache.read_text())
    except (OSError, ValueError):  # none yet, or unreadable: measure again
        cached = {}
    if cached.get("key") == key:
        # The best checkpoint is the same, but training may have gone on without beating it.
        row = {"precision": study.precision, **cached["row"], **training_record(folder)}
        if (
            study.navigate and cached.get("navigation_key") != nav_key
        ):  # a new policy: only navigation is measured again
            onnx_path = folder / "study" / f"{row['variant']}.onnx"
            if not onnx_path.exists():
                export_checkpoint(best, onnx_path, "onnx", image_size)
            row["navigation"] = navigation_success(study.navigation, onnx_path, image_size)
            write_json_atomic(cache, {"key": key, "navigation_key": nav_key, "row": row})
        return row

    module = load_detector_checkpoint(best)
    variant = module.hparams.model
    profile = profile_model(module.model, variant, (image_size, image_size))
    onnx_path = folder / "study" / f"{variant}.onnx"
    export_checkpoint(best, onnx_path, "onnx", image_size)
    accuracy = evaluate(best, study.data, image_size, split=study.split)
    checkpoint = _load_checkpoint(best)
    row = {
        "name": run.name,
        "configs": run.configs,
        "args": run.args,
        "overrides": run.overrides,
        "without_callbacks": run.without_callbacks,
        "variant": variant,
        "model_kwargs": module.hparams.model_kwargs or {},
        "params": profile.params,
        "size_mb": profile.size_mb,
        "macs_no_scan": profile.macs_no_scan,
        "macs_with_scan": profile.macs_with_scan,
        "map50": accuracy["map50"],
        "map50_95": accuracy["map50_95"],
        "split": study.split,
        "precision": study.precision,
        "per_class": accuracy["per_class"],
        "recall_by_side": accuracy["recall_by_side"],
        "best_epoch": int(checkpoint["epoch"]) + 1,
        "selected_on": selection_score(checkpoint),
        **training_record(folder),
        "navigation": navigation_success(study.navigation, onnx_path, image_size) if study.navigate else None,
    }
    if made_by is not None:
        row["provenance"] = made_by
    write_json_atomic(cache, {"key": key, "navigation_key": nav_key, "row": row})
    return row


def _same_measurement(a: dict, b: dict) -> bool:
    return all(a.get(k) == b.get(k) for k in ("map50", "map50_95", "best_epoch", "selected_on"))


def with_provenance(row: dict, earlier: dict, made_by: dict) -> dict:
    """``row`` with a ``provenance``: its own, else that of the same measurement in the ``earlier``
    table (its row's, else the table's, for rows written before rows had their own), else
    ``made_by``."""
    if row.get("provenance"):
        return row
    before = {r.get("name"): r for r in earlier.get("rows", []) if isinstance(r, dict)}.get(row["name"])
    source = made_by
    if before is not None and _same_measurement(before, row):
        source = before.get("provenance") or {k: earlier[k] for k in made_by if k in earlier} or made_by
    return {**row, "provenance": source}


def selection_score(checkpoint: dict) -> dict | None:
    """What the run's ``ModelCheckpoint`` chose ``best.ckpt`` on: its monitor and best value (val)."""
    for key, state in checkpoint.get("callbacks", {}).items():
        if key.startswith("ModelCheckpoint") and state.get("best_model_score") is not None:
            return {"monitor": state["monitor"], "value": float(state["best_model_score"])}
    return None


def _file_identity(path: Path) -> dict:
    stat = path.stat()
    return {"mtime": stat.st_mtime, "size": stat.st_size}


def navigation_policy(nav: NavigationEval) -> Path:
    from edgenavmamba.cli import default_policy

    return Path(nav.policy) if nav.policy else default_policy(nav.scenario)


def navigation_success(nav: NavigationEval, detector: Path, image_size: int) -> dict:
    """Success with this detector in the loop, over the study's fixed episode seeds."""
    from edgenavmamba.navigation.rollout import EpisodeSetup, run_episodes_parallel

    policy = navigation_policy(nav)
    setup = EpisodeSetup(str(policy), nav.scenario, f"onnx:{detector}", image_size)
    result = run_episodes_parallel(setup, nav.episodes, nav.seed, nav.workers, progress=False)
    from edgenavmamba.measure import repo_relative

    # The shipped policy is an absolute path into the package: recorded relative to the checkout.
    return {"scenario": nav.scenario, "policy": repo_relative(str(policy)), **result}


# --------------------------------------------------------------------------------------------
# The study
# --------------------------------------------------------------------------------------------
def run_study(
    config: str | Path,
    only: list[str] | None = None,
    train: bool = True,
    nav_episodes: int | None = None,
    out: str | Path = "runs/ablate/{study}.json",
    plot: str | Path | None = "runs/ablate/{study}.png",
) -> Path:
    """Train what is unfinished, measure every finished run, write the table (and the plot).

    With ``only``, the other runs' rows of an existing table at ``out`` are kept.
    """
    from edgenavmamba.measure import git_commit, provenance, repo_relative, write_results

    commit = git_commit()  # the code the runs trained with, before hours of other commits land
    made_by = provenance(commit)
    study, path = load_study(config)
    out = Path(str(out).format(study=path.stem))  # each study its own files by default
    plot = Path(str(plot).format(study=path.stem)) if plot else None
    if nav_episodes is not None:
        if nav_episodes < 1:
            raise EdgeNavError(f"--nav-episodes must be at least 1, got {nav_episodes}")
        study.navigation.episodes = nav_episodes
    runs = study.runs
    if only:
        unknown = sorted(set(only) - {r.name for r in runs})
        if unknown:
            raise EdgeNavError(f"{path}: no run(s) named {', '.join(unknown)}; runs: {', '.join(r.name for r in runs)}")
        runs = [r for r in runs if r.name in only]
    started = time.perf_counter()
    if train:  # all training first: measuring never holds up the next fit
        for run in runs:
            train_run(study, run)
    earlier = _earlier_table(Path(out))
    rows = {}
    if only:  # keep the other runs' rows of an earlier table; one written before rows had their
        # own precision was trained at its table's
        kept = [r for r in earlier.get("rows", []) if isinstance(r, dict) and "name" in r]
        rows = {r["name"]: {"precision": earlier.get("precision"), **r} for r in kept}
    for run in runs:
        if (run_dir(study, run) / "checkpoints" / "best.ckpt").is_file():
            print(f"[{run.name}] measuring", flush=True)
            rows[run.name] = measure_run(study, run, made_by)
    # In the study's order, each with where it came from.
    rows = [with_provenance(rows[r.name], earlier, made_by) for r in study.runs if r.name in rows]
    time_side_by_side(study, rows)
    payload = {
        "benchmark": "study",
        "study": repo_relative(str(path)),  # a shipped study resolves to this checkout's absolute path
        "data": study.data,
        "max_epochs": {run.name: max_epochs(study, run) for run in study.runs},
        "precision": study.precision,
        "navigation": asdict(study.navigation) if study.navigate else None,
        "complete": len(rows) == len(study.runs),
        "not_trained": [r.name for r in study.runs if r.name not in {row["name"] for row in rows}],
        "rows": rows,
        "wall_s": time.perf_counter() - started,
    }
    written = write_results(out, payload, commit=commit)
    if plot and rows:
        plot_accuracy_latency(rows, Path(plot))
    return written


def _earlier_table(path: Path) -> dict:
    """The table a run writes over, or ``{}`` when there is none (or it cannot be read)."""
    try:
        table = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return table if isinstance(table, dict) and isinstance(table.get("rows"), list) else {}


def time_side_by_side(study: StudyConfig, rows: list[dict]) -> None:
    """Time every row's ONNX export again, one thread, round-robin in this one process, so that the
    latencies in the table are comparable (runs measured at different times meet different noise).

    A kept row whose run folder is not on this machine (trained elsewhere) keeps the latency it was
    timed with, and its ``latency_timing`` says so."""
    import numpy as np

    from edgenavmamba.export import INPUT_NAME, onnx_session
    from edgenavmamba.measure import round_robin

    image = np.random.default_rng(0).standard_normal((1, 3, study.image_size, study.image_size)).astype(np.float32)
    runners = {}
    for row in rows:
        onnx = RUNS / row["name"] / "study" / f"{row['variant']}.onnx"
        if not onnx.is_file():
            continue
        session = onnx_session(onnx, threads=1)
        runners[row["name"]] = lambda session=session: session.run(None, {INPUT_NAME: image})
    stats = round_robin(runners, study.latency_repeats)
    for row in rows:
        if row["name"] in stats:
            row["latency_ms_p50"], row["latency_ms_p90"] = stats[row["name"]]["p50_ms"], stats[row["name"]]["p90_ms"]
            row["latency_timing"] = f"round-robin over {len(stats)} runs, {study.latency_repeats} rounds"
        elif "earlier run" not in row.get("latency_timing", ""):
            row["latency_timing"] = f"an earlier run: {row.get('latency_timing', 'timed alone')}"


def plot_accuracy_latency(rows: list[dict], out: Path) -> Path:
    """mAP@0.5:0.95 against one-thread ONNX latency, marker area by params. Each marker carries its
    row number and the legend names the runs: with a dozen runs, labels beside the points collide."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from edgenavmamba.measure import save_figure

    figure, axes = plt.subplots(figsize=(9, 4.8), dpi=120)
    colors = plt.get_cmap("tab20").colors
    for number, row in enumerate(rows, start=1):
        x, y = row["latency_ms_p50"], row["map50_95"]
        color = colors[(number - 1) % len(colors)]
        axes.scatter(x, y, s=row["params"] / 5e3, alpha=0.6, color=color, label=f"{number}. {row['name']}")
        axes.annotate(str(number), (x, y), ha="center", va="center", fontsize=7)
    axes.set_xscale("log")  # latencies span two orders of magnitude
    ticks = [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000]
    low, high = axes.get_xlim()
    ticks = [t for t in ticks if low <= t <= high]
    axes.set_xticks(ticks, [str(t) for t in ticks])
    axes.minorticks_off()
    legend = axes.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=7, frameon=False)
    for handle in legend.legend_handles:
        handle.set_sizes([30])
    axes.set_xlabel("onnxruntime latency, 1 thread, p50 (ms)")
    axes.set_ylabel(f"{rows[0].get('split', 'val')} mAP@0.5:0.95")
    axes.set_title("Ablations: accuracy against latency (marker area ~ params)")
    axes.grid(alpha=0.3)
    figure.tight_layout()
    return save_figure(figure, out)
