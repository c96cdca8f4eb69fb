"""``edgenav bench``: the edge figures of the detectors, teacher vs student, fp32 vs int8, in one run.

For every model (an exported ``.onnx`` with its card; with torch installed also a ``.ckpt``,
exported on the fly, or a registered variant exported with random weights, labelled ``untrained``),
precision and thread count:
onnxruntime latency p50 / p90 at batch 1, throughput, CPU time per inference (the process's CPU
time, all threads), file size, parameters and MACs in both conventions (profiled with torch when it
is installed, else read from the model card); with ``--power``, mean power during the run and
energy per inference (mean power x mean latency), also above the idle power measured first.

Without ``--power`` the models are timed round-robin (one call each in turn, ``repeats`` rounds) so
that the machine's noise falls on all of them alike: read the table as ratios. With ``--power``,
each model runs in a block of its own (at least ``min_block_s``, 5 s: the Jetson's INA3221 updates
about once a second), since power cannot be attributed to interleaved calls; the idle power is the
mean over 5 s before any model runs. Multi-threaded sessions run with spinning off, so that CPU time counts work.
"""

from __future__ import annotations

import json
import os
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from edgenavmamba.edge.detector import OnnxDetector
from edgenavmamba.edge.power import POWER_KINDS, PowerSampler, idle_power_w, open_power_reader
from edgenavmamba.edge.preprocess import MissingModelCardWarning
from edgenavmamba.edge.session import card_path, load_card, onnx_session
from edgenavmamba.errors import EdgeNavError
from edgenavmamba.weights import EDGE_STUDENT, WEIGHTS_DIR

#: ``edgenav bench``'s result file; the project's table (benchmarks/results/) only when --out names it.
DEFAULT_OUT = Path("runs/bench/edge_bench.json")
#: The shipped detectors ``edgenav bench`` times by default (a checkpoint is exported on the fly).
SHIPPED = ("edgenavmamba_teacher", "edgenavmamba_teacher_stride4", "edgenavmamba_teacher_dfl", "edgenavmamba_student",
           EDGE_STUDENT)  # fmt: skip
BYTES_PER_MB = 2**20
_PROFILES: dict[tuple, Any] = {}
RATIO_KEYS = ("latency_ms_p50", "cpu_ms_per_inference", "params", "file_mb", "macs_no_scan", "macs_with_scan",
              "energy_mj_per_inference")  # fmt: skip


@dataclass
class BenchModel:
    """One ONNX file to time."""

    name: str
    path: Path
    precision: str
    card: dict[str, Any] | None
    untrained: bool = False
    source: Path | None = None  # what was asked for, when the file timed was made from it (a .ckpt)


def all_threads() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def shipped_model(name: str) -> Path | None:
    """The shipped ``name.onnx``, else ``name.ckpt`` (exported on the fly, with torch), else None."""
    for suffix in (".onnx", ".ckpt"):
        if (WEIGHTS_DIR / f"{name}{suffix}").is_file():
            return WEIGHTS_DIR / f"{name}{suffix}"
    return None


def _has_torch() -> bool:
    import importlib.util

    return importlib.util.find_spec("torch") is not None


def int8_sibling(path: Path) -> Path:
    """Where ``edgenav export --int8`` puts the int8 copy by convention: ``<stem>_int8.onnx``."""
    return path.with_name(f"{path.stem}_int8{path.suffix}")


def _training_code(what: str):
    try:
        import torch

        from edgenavmamba.training import callbacks, module
    except ImportError as error:
        raise EdgeNavError(
            f"{what} needs torch and the training code ({error.name} is missing); on a device, pass exported "
            "--models FILE.onnx (edgenav export on a machine with torch)"
        ) from error
    return torch, callbacks, module


def export_checkpoints(paths: list[Path], image_size: int, folder: Path) -> list[Path]:
    """Detector checkpoints exported to fp32 ONNX (with cards) in ``folder``."""
    _, callbacks, _ = _training_code(f"benchmarking {paths[0].name}")
    return [callbacks.export_checkpoint(path, folder / f"{path.stem}.onnx", "onnx", image_size) for path in paths]


def export_variants(names: list[str], image_size: int, folder: Path) -> list[Path]:
    """Registered variants with random weights (seed 0), exported with the project's export code."""
    torch, callbacks, module = _training_code("--variants")
    from edgenavmamba.measure import write_json_atomic

    paths = []
    for name in names:
        torch.manual_seed(0)
        path = callbacks.export_model(module.DetectorModule(model=name), folder / f"{name}.onnx", "onnx", image_size,
                                      {}, None)  # fmt: skip
        card = load_card(path) or {}
        card["untrained"] = True
        write_json_atomic(card_path(path), card)
        paths.append(path)
    return paths


def collect_models(
    models: list[str | os.PathLike],
    int8: bool,
    calib_data: str | os.PathLike | None,
    calib_images: int,
    folder: Path,
    sources: dict[Path, Path] | None = None,
    min_intensity: int | None = None,
) -> list[BenchModel]:
    """The files to time: each model, and with ``int8`` its int8 copy (found beside it or quantized).

    ``sources`` maps files made here to what they were made from (named in the rows).
    """
    sources = sources or {}
    entries: list[BenchModel] = []
    for model in models:
        path = Path(model)
        if not path.is_file():
            raise EdgeNavError(f"{path}: no such ONNX detector; export one with edgenav export")
        card = load_card(path)
        name = str((card or {}).get("variant") or path.stem.removesuffix("_int8"))
        precision = str((card or {}).get("precision", "fp32"))
        untrained = bool((card or {}).get("untrained", False))
        entries.append(BenchModel(name, path, precision, card, untrained, sources.get(path)))
        if not int8 or precision != "fp32":
            continue
        quantized = int8_sibling(path)
        if not quantized.is_file():
            if calib_data is None:
                raise EdgeNavError(
                    f"--int8: no {quantized.name} beside {path}; pass --calib-data DATASET to quantize it here, or "
                    f"make it with edgenav export --weights {path} --int8 --calib-data DATASET --out {quantized}"
                )
            from edgenavmamba.edge.quantize import MIN_INT8_INTENSITY, quantize_int8

            quantized = quantize_int8(
                path,
                folder / f"{name}_{len(entries)}_int8.onnx",
                calib_data,
                calib_images,
                min_intensity=MIN_INT8_INTENSITY if min_intensity is None else min_intensity,
            )
        entries.append(BenchModel(name, quantized, "int8", load_card(quantized), untrained, sources.get(path)))
    seen: dict[tuple[str, str], int] = {}
    for entry in entries:  # two files of one variant: tell them apart by file name
        seen[(entry.name, entry.precision)] = seen.get((entry.name, entry.precision), 0) + 1
    for entry in entries:
        if seen[(entry.name, entry.precision)] > 1:
            entry.name = f"{entry.name} ({(entry.source or entry.path).name})"
    return entries


def model_figures(card: dict[str, Any] | None, input_size: tuple[int, int]) -> dict[str, Any]:
    """Parameters and MACs (no scan / with scan): profiled with torch if it is installed, else from the card."""
    figures: dict[str, Any] = {"params": None, "macs_no_scan": None, "macs_with_scan": None, "figures_from": None}
    variant = (card or {}).get("variant")
    if variant:
        key = (variant, json.dumps(card.get("model_kwargs", {}), sort_keys=True), tuple(input_size))
        if key not in _PROFILES:
            try:
                from edgenavmamba.models import create_detector
                from edgenavmamba.models.profile import profile_model

                model = create_detector(variant, **card.get("model_kwargs", {}))
                _PROFILES[key] = profile_model(model, variant, input_size)
            except Exception:  # no torch here (ImportError), or a variant this install does not know
                _PROFILES[key] = None
        profile = _PROFILES[key]
        if profile is not None:
            return {"params": profile.params, "macs_no_scan": profile.macs_no_scan,
                    "macs_with_scan": profile.macs_with_scan, "figures_from": "torch profile"}  # fmt: skip
    if card and "params" in card:
        figures.update({key: card.get(key) for key in ("params", "macs_no_scan", "macs_with_scan")})
        figures["figures_from"] = "model card"
    return figures


def _time_block(fn, repeats: int, warmup: int, min_seconds: float, sampler: PowerSampler | None) -> dict[str, float]:
    import time

    for _ in range(warmup):
        fn()
    wall, cpu = [], []
    if sampler is not None:
        sampler.start()
    start = time.perf_counter()
    while len(wall) < repeats or time.perf_counter() - start < min_seconds:
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append((time.perf_counter() - t0) * 1e3)
        cpu.append((time.process_time() - c0) * 1e3)
    stats = {"p50_ms": float(np.percentile(wall, 50)), "p90_ms": float(np.percentile(wall, 90)),
             "mean_ms": float(np.mean(wall)), "cpu_ms": float(np.mean(cpu)), "repeats": len(wall)}  # fmt: skip
    if sampler is not None:
        stats["power_w"] = sampler.stop()
        stats["power_samples"] = len(sampler.samples)
    return stats


def add_ratios(rows: list[dict[str, Any]]) -> None:
    """``vs_teacher`` (row / teacher) and, for int8 rows, ``vs_fp32`` (row / the same model in fp32)."""

    def ratio(a, b):
        return a / b if isinstance(a, (int, float)) and isinstance(b, (int, float)) and b else None

    def find(model: str | None, precision: str, threads: int) -> dict[str, Any] | None:
        return next((r for r in rows if r["model"] == model and r["precision"] == precision
                     and r["threads"] == threads), None)  # fmt: skip

    teacher = next((r["model"] for r in rows if "teacher" in r["model"]), None)
    for row in rows:
        base = find(teacher, row["precision"], row["threads"])
        if base is not None and base is not row:
            row["vs_teacher"] = {key: ratio(row[key], base[key]) for key in RATIO_KEYS}
        fp32 = find(row["model"], "fp32", row["threads"]) if row["precision"] != "fp32" else None
        if fp32 is not None:
            row["vs_fp32"] = {key: ratio(row[key], fp32[key]) for key in RATIO_KEYS}


def run_bench(
    models: list[str | os.PathLike] | None = None,
    variants: list[str] | None = None,
    image_size: int = 224,
    int8: bool = False,
    calib_data: str | os.PathLike | None = None,
    calib_images: int = 64,
    min_intensity: int | None = None,
    threads: list[int] | None = None,
    repeats: int = 50,
    warmup: int = 5,
    power: str | None = None,
    min_block_s: float = 5.0,
    progress: bool = False,
) -> dict[str, Any]:
    """Time the models; the result (``rows`` and run settings) as :func:`edgenavmamba.measure.write_results` takes it.

    ``models``: ONNX files, or checkpoints to export at ``image_size`` (needs torch); default: the
    shipped teacher and students (:data:`SHIPPED`). ``variants``: registered
    names exported with random weights at ``image_size`` (needs torch). ``threads``: default 1 and
    all cores.
    """
    if power is not None and power not in POWER_KINDS:
        raise EdgeNavError(f"unknown --power {power!r}; use one of {', '.join(POWER_KINDS)}")
    reader = open_power_reader(power) if power else None  # fail before any work when there is none
    models = [Path(m) for m in models or []]
    if not models and not variants:
        models = [shipped_model(name) for name in SHIPPED]
        # On a device without torch, the shipped ONNX files only (a checkpoint needs torch to export).
        models = [m for m in models if m is not None and (m.suffix == ".onnx" or _has_torch())]
        if not models:
            raise EdgeNavError(
                f"no shipped detector in {WEIGHTS_DIR} ({', '.join(f'{n}.onnx' for n in SHIPPED)}); pass --models "
                "FILE.onnx ..., or --variants edgenavmamba_student ... to time untrained exports (needs torch)"
            )
    threads = sorted(set(threads or [1, all_threads()]))
    if any(t < 1 for t in threads):
        raise EdgeNavError(f"--threads must be positive integers, got {threads}")
    try:
        with tempfile.TemporaryDirectory(prefix="edgenav-bench-") as tmp:
            folder = Path(tmp)
            checkpoints = [m for m in models if m.suffix == ".ckpt"]
            sources = {}
            if checkpoints:
                sources = dict(zip(export_checkpoints(checkpoints, image_size, folder), checkpoints, strict=True))
                exported = {ckpt: onnx for onnx, ckpt in sources.items()}
                models = [exported.get(m, m) for m in models]
            if variants:
                models += export_variants(list(variants), image_size, folder)
            entries = collect_models(models, int8, calib_data, calib_images, folder, sources, min_intensity)
            idle_w = idle_power_w(reader) if reader else None
            rows = _measure(entries, threads, repeats, warmup, reader, min_block_s, idle_w, progress)
    finally:
        if reader is not None:
            reader.close()
    add_ratios(rows)
    return {
        "benchmark": "edge",
        "batch": 1,
        "threads": threads,
        "repeats": repeats,
        "warmup": warmup,
        "schedule": "blocks" if reader else "round_robin_rotating",
        "intra_op_spinning": "off for threads > 1",
        "power": {"reader": reader.name, "idle_w": idle_w} if reader else None,
        "rows": rows,
    }


def _measure(entries, threads, repeats, warmup, reader, min_block_s, idle_w, progress) -> list[dict[str, Any]]:
    from edgenavmamba.measure import repo_relative, round_robin

    rng = np.random.default_rng(0)
    prepared = {}
    for entry in entries:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", MissingModelCardWarning)  # figures say "none" for a card-less file
            detector = OnnxDetector(entry.path)
        width, height = detector.size
        frame = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
        prepared[entry.path] = (
            detector.input_name,
            detector.preprocess(frame),
            model_figures(entry.card, (height, width)),
        )
    rows = []
    for count in threads:
        runners = {}
        for entry in entries:
            session = onnx_session(entry.path, count, allow_spinning=count == 1)
            name, x, _ = prepared[entry.path]
            runners[str(entry.path)] = lambda s=session, feed={name: x}: s.run(None, feed)
        if reader is None:
            stats = round_robin(runners, repeats, warmup, progress)
        else:
            stats = {
                key: _time_block(fn, repeats, warmup, min_block_s, PowerSampler(reader)) for key, fn in runners.items()
            }
        for entry in entries:
            s = stats[str(entry.path)]
            _, x, figures = prepared[entry.path]
            power_w = s.get("power_w")
            rows.append(
                {
                    "model": entry.name,
                    "precision": entry.precision,
                    "threads": count,
                    "latency_ms_p50": s["p50_ms"],
                    "latency_ms_p90": s["p90_ms"],
                    "latency_ms_mean": s["mean_ms"],
                    "throughput_per_s": 1e3 / s["mean_ms"],
                    "cpu_ms_per_inference": s["cpu_ms"],
                    "repeats": s["repeats"],
                    "file": entry.path.name,
                    "source": repo_relative(str(entry.source)) if entry.source else None,  # no machine paths
                    "file_mb": entry.path.stat().st_size / BYTES_PER_MB,
                    **figures,
                    "input_size": list(x.shape[2:]),
                    "untrained": entry.untrained,
                    "power_w_mean": power_w,
                    "energy_mj_per_inference": power_w * s["mean_ms"] if power_w is not None else None,
                    "energy_mj_per_inference_above_idle": (power_w - idle_w) * s["mean_ms"]
                    if power_w is not None and idle_w is not None
                    else None,
                }
            )
    return rows


def markdown_table(result: dict[str, Any]) -> str:
    """The rows as a Markdown table (ratios to the teacher in the last columns)."""

    def num(value, fmt: str) -> str:
        return "" if value is None else format(value, fmt)

    energy = any(r["energy_mj_per_inference"] is not None for r in result["rows"])
    header = ["model", "precision", "threads", "p50 / p90 ms", "inferences/s", "CPU ms/inference", "params",
              "file MiB", "GMACs (no scan / scan)", "p50 vs teacher", "MB vs teacher"]  # fmt: skip
    if energy:
        header[9:9] = ["power W", "mJ/inference"]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for r in result["rows"]:
        macs = ""
        if r["macs_no_scan"] is not None:
            macs = f"{r['macs_no_scan'] / 1e9:.3f} / {r['macs_with_scan'] / 1e9:.3f}"
        vs = r.get("vs_teacher", {})
        cells = [
            f"`{r['model']}`" + (" (untrained)" if r["untrained"] else ""),
            r["precision"],
            str(r["threads"]),
            f"{r['latency_ms_p50']:.2f} / {r['latency_ms_p90']:.2f}",
            f"{r['throughput_per_s']:.1f}",
            f"{r['cpu_ms_per_inference']:.2f}",
            num(r["params"], ",d"),
            f"{r['file_mb']:.2f}",
            macs,
            num(vs.get("latency_ms_p50"), ".2f"),
            num(vs.get("file_mb"), ".2f"),
        ]
        if energy:
            cells[9:9] = [num(r["power_w_mean"], ".2f"), num(r["energy_mj_per_inference"], ".2f")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
