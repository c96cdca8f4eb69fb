"""The ``edgenav`` command.

``fit``, ``validate``, ``test`` and ``predict`` are LightningCLI's own subcommands, handed the rest
of the command line untouched. The project's other commands sit beside them in this small
dispatcher: each parses its arguments and calls a function that does the work, so everything is
reachable from Python too. Heavy modules are imported only by the command that needs them.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from edgenavmamba import __version__
from edgenavmamba.errors import EdgeNavError
from edgenavmamba.weights import DEFAULT_DETECTOR, policy_zip

LIGHTNING_COMMANDS = {
    "fit": "train a detector (LightningCLI; --config FILE, see configs/)",
    "validate": "validate a detector (LightningCLI)",
    "test": "test a detector (LightningCLI)",
    "predict": "boxes for images, a folder or a video: --weights W --source S (else LightningCLI's predict)",
}


CONFIG_DIR = Path(__file__).parent / "configs"
# The default detector of run, navigate, evaluate and predict: the shipped edge student
# (see edgenavmamba/weights/README.md).
DETECTOR_HELP = f"the shipped edge student, {DEFAULT_DETECTOR.relative_to(DEFAULT_DETECTOR.parents[2]).as_posix()}"


def _int_at_least(minimum: int, text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < minimum:
        raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {value}")
    return value


def positive_int(text: str) -> int:
    """An argparse type: an integer of at least 1."""
    return _int_at_least(1, text)


def non_negative_int(text: str) -> int:
    """An argparse type: an integer of at least 0."""
    return _int_at_least(0, text)


def shipped_configs() -> list[str]:
    return sorted(str(p.relative_to(CONFIG_DIR)) for p in CONFIG_DIR.rglob("*.yaml"))


def resolve_config(value: str) -> str:
    """A ``--config`` value: an existing path as is, else a config shipped with the package.

    ``student.yaml``, ``configs/student.yaml`` and ``ablations/student_no_kd.yaml`` all name shipped
    configs, from any directory (as Ultralytics resolves ``yolo11n.yaml``).
    """
    if Path(value).exists():
        return value
    name = value.removeprefix("configs/")
    for candidate in (CONFIG_DIR / name, CONFIG_DIR / f"{name}.yaml"):
        if candidate.is_file():
            return str(candidate)
    raise EdgeNavError(f"config {value!r} not found; pass a YAML path or one of: {', '.join(shipped_configs())}")


def resolve_config_args(argv: Sequence[str]) -> list[str]:
    resolved, args = [], list(argv)
    for i, arg in enumerate(args):
        if i > 0 and args[i - 1] in ("--config", "-c"):
            arg = resolve_config(arg)
        elif arg.startswith("--config="):
            arg = "--config=" + resolve_config(arg.split("=", 1)[1])
        resolved.append(arg)
    return resolved


def run_lightning(argv: Sequence[str]) -> int:
    """Hand ``argv`` (starting with the subcommand) to LightningCLI."""
    import warnings

    from lightning.pytorch.cli import LightningCLI

    from edgenavmamba.data.datamodule import YoloDataModule

    # We pass the process's own arguments, config names resolved; Lightning warns about exactly that.
    warnings.filterwarnings("ignore", message="LightningCLI's args parameter")
    from edgenavmamba.training.module import DetectorModule

    LightningCLI(
        DetectorModule,
        YoloDataModule,
        subclass_mode_model=True,
        subclass_mode_data=True,
        args=resolve_config_args(argv),
        save_config_kwargs={"overwrite": True},
        # Raise instead of printing usage, so that a bad key becomes one line (see main).
        parser_kwargs={"exit_on_error": False, **{c: {"exit_on_error": False} for c in LIGHTNING_COMMANDS}},
    )
    return 0


def config_error_line(error: argparse.ArgumentError) -> str:
    """jsonargparse's nested report, cut to its most specific line."""
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    specific = next((line for line in lines if "not accepted" in line or "is required" in line), "")
    return " ".join(dict.fromkeys([lines[0] if lines else "invalid configuration", specific])).strip()


# --------------------------------------------------------------------------------------------
# info
# --------------------------------------------------------------------------------------------
def _add_info_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", nargs="?", help="registered model name (default: every variant)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.add_argument("--img-size", type=int, default=224, help="square input side in pixels (default 224)")
    parser.add_argument("--d-state", type=int, default=None, help="override the SSM state size")


def _run_info(args: argparse.Namespace) -> int:
    from edgenavmamba.models import create_detector, list_detectors
    from edgenavmamba.models.profile import profile_model

    names = [args.name] if args.name else list_detectors()
    overrides = {} if args.d_state is None else {"d_state": args.d_state}
    profiles = [
        profile_model(create_detector(name, **overrides), name, (args.img_size, args.img_size)) for name in names
    ]
    if args.json:
        rows = [p.to_dict() for p in profiles]
        print(json.dumps(rows[0] if args.name else rows, indent=2))
        return 0
    width = max(len("model"), *(len(p.name) for p in profiles))
    print(f"{'model':{width}s} {'params':>10s} {'size MB':>8s} {'GMACs':>7s} {'GMACs+scan':>11s}")
    for p in profiles:
        gmacs, gmacs_scan = p.macs_no_scan / 1e9, p.macs_with_scan / 1e9
        print(f"{p.name:{width}s} {p.params:>10,d} {p.size_mb:>8.2f} {gmacs:>7.3f} {gmacs_scan:>11.3f}")
    print(f"at {args.img_size}x{args.img_size}; GMACs without the scan (the paper's convention), then with it")
    return 0


# --------------------------------------------------------------------------------------------
# dataset
# --------------------------------------------------------------------------------------------
def _add_dataset_args(parser: argparse.ArgumentParser) -> None:
    from edgenavmamba.data.generate import GenerateConfig

    defaults = GenerateConfig()
    sub = parser.add_subparsers(dest="dataset_command", metavar="ACTION", required=True)
    gen = sub.add_parser("generate", help="render the MiniWorld Shapes set in YOLO format")
    gen.add_argument("--out", required=True, help="output folder (written via OUT.partial)")
    gen.add_argument("--num-images", type=int, default=defaults.num_images)
    gen.add_argument("--image-size", type=int, default=defaults.image_size)
    gen.add_argument("--seed", type=int, default=defaults.seed)
    gen.add_argument("--workers", type=int, default=1, help="render processes, one env each")
    gen.add_argument("--val-fraction", type=float, default=defaults.val_fraction, help="for model selection")
    gen.add_argument(
        "--test-fraction", type=float, default=defaults.test_fraction, help="held out: reported, never trained on"
    )
    gen.add_argument("--no-domain-rand", action="store_true", help="fixed lighting, textures and camera")
    gen.add_argument(
        "--min-visible-pixels",
        type=int,
        default=defaults.min_visible_pixels,
        help="objects with fewer visible pixels get no label",
    )
    gen.add_argument(
        "--min-visible-side", type=int, default=defaults.min_visible_side, help="or a visible side shorter than this"
    )
    gen.add_argument("--overwrite", action="store_true", help="replace OUT if it exists")
    preview = sub.add_parser("preview", help="draw boxes and class names on a grid of images")
    preview.add_argument("root", help="YOLO dataset folder or data.yaml")
    preview.add_argument("--out", required=True, help="PNG to write")
    preview.add_argument("--split", default="train")
    preview.add_argument("--num", type=int, default=16, help="images in the grid")
    preview.add_argument("--min-boxes", type=int, default=0, help="only images with at least this many boxes")
    preview.add_argument("--scale", type=int, default=1, help="upscale each tile")
    preview.add_argument("--seed", type=int, default=0)
    preview.add_argument("--augment", action="store_true", help="show each image as training augments it")
    preview.add_argument("--mosaic", type=float, default=0.0, help="share of mosaics (as data.init_args.mosaic)")
    preview.add_argument(
        "--copy-paste", type=float, default=0.0, help="share given pasted small boxes (as data.init_args.copy_paste)"
    )
    check = sub.add_parser("check", help="count images and objects, list every problem (exit 1 if any)")
    check.add_argument("root", help="YOLO dataset folder or data.yaml")
    check.add_argument("--json", action="store_true")


def _run_dataset(args: argparse.Namespace) -> int:
    if args.dataset_command == "generate":
        from edgenavmamba.data.generate import GenerateConfig, generate_dataset

        config = GenerateConfig(
            num_images=args.num_images,
            image_size=args.image_size,
            seed=args.seed,
            val_fraction=args.val_fraction,
            test_fraction=args.test_fraction,
            domain_rand=not args.no_domain_rand,
            min_visible_pixels=args.min_visible_pixels,
            min_visible_side=args.min_visible_side,
        )
        summary = generate_dataset(args.out, config, workers=args.workers, overwrite=args.overwrite)
        counts = " + ".join(f"{n} {split}" for split, n in summary["images"].items())
        print(
            f"wrote {counts} images to {args.out} "
            f"in {summary['wall_time_s']:.1f} s ({summary['images_per_s']:.1f} images/s)"
        )
        return 0
    if args.dataset_command == "preview":
        from edgenavmamba.data.preview import preview_grid

        path = preview_grid(
            args.root, args.out, args.split, args.num, args.min_boxes, args.seed, args.scale,
            augment=args.augment, mosaic=args.mosaic, copy_paste=args.copy_paste,
        )  # fmt: skip
        print(f"wrote {path}")
        return 0
    from edgenavmamba.data.yolo import check_dataset, format_report, open_dataset

    report = check_dataset(open_dataset(args.root))
    print(json.dumps(report.to_dict(), indent=2) if args.json else format_report(report))
    return 1 if report.problems else 0


# --------------------------------------------------------------------------------------------
# evaluate, export
# --------------------------------------------------------------------------------------------
def _add_evaluate_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--weights",
        default=str(DEFAULT_DETECTOR),
        help=f"a .ckpt from edgenav fit, or an exported .onnx (default: {DETECTOR_HELP})",
    )
    parser.add_argument("--data", required=True, help="YOLO dataset folder or data.yaml")
    parser.add_argument("--split", default="val", help="the split to score: val (default) or test")
    parser.add_argument("--image-size", type=int, default=None, help="default: the ONNX input's, or 224")
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--pr-curve", type=Path, default=None, help="also plot each class's PR curve to this PNG")
    parser.add_argument("--json", action="store_true")


def _run_evaluate(args: argparse.Namespace) -> int:
    from edgenavmamba.evaluate import evaluate, plot_pr_curves

    if args.pr_curve is not None and args.pr_curve.suffix.lower() != ".png":
        raise EdgeNavError(f"--pr-curve {args.pr_curve}: the plot is a PNG; name a .png file")
    result = evaluate(args.weights, args.data, args.image_size, args.batch_size, args.split, args.pr_curve is not None)
    if args.pr_curve is not None:
        print(f"wrote {plot_pr_curves(result, args.pr_curve)}", file=sys.stderr if args.json else sys.stdout)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"{result['weights']} on {result['data']} ({result['images']} {result['split']} images)")
    print(f"mAP@0.5 {result['map50']:.4f}   mAP@0.5:0.95 {result['map50_95']:.4f}")
    for name, ap in result["per_class"].items():
        print(f"  {name:10s} AP@0.5 {ap['ap50']:.4f}   AP@0.5:0.95 {ap['ap50_95']:.4f}")
    recall = ", ".join(
        f"{side} {r['recall']:.2f} ({r['boxes']})" for side, r in result["recall_by_side"].items() if r["boxes"]
    )
    print(f"recall by box side at confidence 0.25, IoU 0.5 (boxes): {recall}")
    return 0


def _add_export_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--weights", required=True, help="a .ckpt from edgenav fit (with --int8: or an .onnx)")
    parser.add_argument(
        "--format",
        choices=["onnx", "pt2", "ckpt"],
        default="onnx",
        help="ONNX, torch.export's .pt2, or a weights-only .ckpt (no optimizer or teacher state)",
    )
    parser.add_argument("--out", required=True, help="file to write (a model card JSON goes beside it)")
    parser.add_argument("--image-size", type=int, default=224)
    parser.add_argument(
        "--int8",
        action="store_true",
        help="write an int8 ONNX (static QDQ, per-channel; from a .ckpt the fp32 export is quantized)",
    )
    parser.add_argument("--calib-data", default=None, help="--int8: YOLO dataset folder; its images/train calibrate")
    parser.add_argument("--calib-images", type=positive_int, default=64, help="--int8: calibration images (default 64)")
    _add_min_intensity_arg(parser)
    parser.add_argument(
        "--int8-op-types",
        nargs="+",
        choices=["Conv", "MatMul", "Gemm"],
        default=["Conv", "MatMul", "Gemm"],
        metavar="OP",
        help="--int8: the layer types to quantize (default: Conv MatMul Gemm); Conv alone keeps the scan's "
        "x / dt projections (MatMul, Gemm) float",
    )
    parser.add_argument(
        "--int8-keep-float",
        nargs="+",
        default=[],
        metavar="MODULE",
        help="--int8: modules whose layers stay float (e.g. head.predict, the box / class output layer)",
    )
    parser.add_argument(
        "--int8-calibration",
        choices=["minmax", "percentile", "entropy"],  # edge.quantize.CALIBRATION_METHODS (not imported here)
        default="minmax",
        help="--int8: how activation ranges are calibrated (onnxruntime's CalibrationMethod; default minmax)",
    )


def _add_min_intensity_arg(
    parser: argparse.ArgumentParser, default: str = "edgenavmamba.edge.quantize.MIN_INT8_INTENSITY"
) -> None:
    parser.add_argument(
        "--int8-min-intensity",
        type=non_negative_int,
        default=None,
        metavar="N",
        help="--int8: quantize only runs of Conv/MatMul layers that do at least N multiply-accumulates per "
        f"value entering or leaving int8 (default: {default}; 0 quantizes every layer that fuses)",
    )


def _min_intensity(args: argparse.Namespace) -> int:
    from edgenavmamba.edge.quantize import MIN_INT8_INTENSITY

    return MIN_INT8_INTENSITY if args.int8_min_intensity is None else args.int8_min_intensity


def _run_export(args: argparse.Namespace) -> int:
    weights = Path(args.weights)
    if args.int8:
        return _run_export_int8(args, weights)
    if weights.suffix == ".onnx":
        raise EdgeNavError(f"{weights}: already ONNX; pass --int8 --calib-data DATASET to quantize it")
    from edgenavmamba.training.callbacks import export_checkpoint

    path = export_checkpoint(args.weights, args.out, args.format, args.image_size)
    print(f"wrote {path} and {path.name}.json")
    return 0


def _run_export_int8(args: argparse.Namespace, weights: Path) -> int:
    import tempfile

    from edgenavmamba.edge.quantize import quantize_int8

    if args.format != "onnx":
        raise EdgeNavError(f"--int8 writes ONNX, not --format {args.format}")
    if args.calib_data is None:
        raise EdgeNavError("--int8 needs --calib-data DATASET: a YOLO folder whose images/train calibrate the ranges")
    int8_options = {
        "min_intensity": _min_intensity(args),
        "op_types": tuple(args.int8_op_types),
        "keep_float": tuple(args.int8_keep_float),
        "calibration": args.int8_calibration,
    }
    if weights.suffix == ".onnx":
        path = quantize_int8(weights, args.out, args.calib_data, args.calib_images, **int8_options)
    else:
        from edgenavmamba.training.callbacks import export_checkpoint

        with tempfile.TemporaryDirectory() as tmp:  # the fp32 export, quantized, then dropped
            fp32 = Path(tmp) / f"{Path(args.out).stem.removesuffix('_int8')}.onnx"
            export_checkpoint(weights, fp32, "onnx", args.image_size)
            path = quantize_int8(fp32, args.out, args.calib_data, args.calib_images, **int8_options)
    print(f"wrote {path} (int8) and {path.name}.json")
    return 0


# --------------------------------------------------------------------------------------------
# run, bench (the edge runtime: no torch)
# --------------------------------------------------------------------------------------------
def _add_run_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--detector", default=None, help=f"detector .onnx (default: {DETECTOR_HELP})")
    parser.add_argument("--policy", default=None, help="policy .onnx (default: the shipped ppo_three_boxes.onnx)")
    parser.add_argument("--source", required=True, help="an image, a folder of images, a video, or a camera index")
    parser.add_argument("--goal", default="red", help="goal class, by name or index (default red)")
    parser.add_argument("--json", action="store_true", help="one JSON line per frame on stdout")
    parser.add_argument("--max-frames", type=int, default=None, help="stop after this many frames")
    parser.add_argument("--threads", type=int, default=0, help="detector threads (default 0: all cores)")
    parser.add_argument("--conf", type=float, default=None, help="confidence threshold (default: the model card's)")


def _run_run(args: argparse.Namespace) -> int:
    from edgenavmamba.edge.pipeline import run_command

    run_command(
        args.detector,
        args.policy,
        args.source,
        args.goal,
        max_frames=args.max_frames,
        json_lines=args.json,
        threads=args.threads,
        conf_threshold=args.conf,
    )
    return 0


def _add_bench_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--models",
        nargs="+",
        default=None,
        metavar="ONNX",
        help="detector .onnx files, or .ckpt (exported here; needs torch); default: the shipped teacher and students",
    )
    parser.add_argument(
        "--variants",
        nargs="+",
        default=None,
        metavar="NAME",
        help="also registered variants, exported with random weights (untrained; needs torch)",
    )
    parser.add_argument("--image-size", type=int, default=224, help="export size of .ckpt models and --variants")
    parser.add_argument("--int8", action="store_true", help="also each model's int8 copy (X_int8.onnx, or quantized)")
    parser.add_argument("--calib-data", default=None, help="--int8: YOLO dataset folder to quantize with")
    parser.add_argument("--calib-images", type=positive_int, default=64)
    # A model quantized here is timed as int8 whether or not int8 pays for it: that is what the bench asks.
    _add_min_intensity_arg(parser, default="0, for a model with no X_int8.onnx beside it")
    parser.add_argument("--threads", type=int, nargs="+", default=None, help="default: 1 and all cores")
    parser.add_argument("--repeats", type=positive_int, default=50)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--power", choices=["jetson", "rpi5"], default=None, help="read power on this device")
    parser.add_argument("--min-block-s", type=float, default=5.0, help="--power: seconds per model at least")
    # Under runs/: the project's own results are written only when --out names them.
    parser.add_argument(
        "--out",
        default="runs/bench/edge_bench.json",
        help="result file, JSON (default %(default)s; the project's: benchmarks/results/edge_bench.json)",
    )
    parser.add_argument("--json", action="store_true", help="print the result JSON instead of a table")


def _run_bench(args: argparse.Namespace) -> int:
    from edgenavmamba.edge.bench import markdown_table, run_bench
    from edgenavmamba.measure import git_commit, write_results

    commit = git_commit()  # the code that was timed, whatever lands while it runs
    result = run_bench(
        models=args.models,
        variants=args.variants,
        image_size=args.image_size,
        int8=args.int8,
        calib_data=args.calib_data,
        calib_images=args.calib_images,
        min_intensity=args.int8_min_intensity or 0,
        threads=args.threads,
        repeats=args.repeats,
        warmup=args.warmup,
        power=args.power,
        min_block_s=args.min_block_s,
        progress=not args.json,
    )
    path = write_results(args.out, result, commit=commit)
    if args.json:
        print(path.read_text(), end="")
    else:
        print(markdown_table(result), end="")
        print(f"wrote {path}")
    return 0


# --------------------------------------------------------------------------------------------
# ablate
# --------------------------------------------------------------------------------------------
def _add_ablate_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default="ablations/study.yaml", help="a study file (default: the shipped one)")
    parser.add_argument("--only", nargs="+", default=None, metavar="RUN", help="train and measure these runs only")
    parser.add_argument("--no-train", action="store_true", help="measure the runs that are trained; train nothing")
    parser.add_argument(
        "--nav-episodes", type=positive_int, default=None, help="override the study's navigation episodes"
    )
    parser.add_argument(
        "--out",
        default="runs/ablate/{study}.json",
        help="result file, JSON ({study}: the study file's name; the project's: benchmarks/results/ablations.json)",
    )
    parser.add_argument(
        "--plot",
        default="runs/ablate/{study}.png",
        help="accuracy-latency plot, '' for none ({study}: the study file's name; the project's: docs/ablations.png)",
    )


def _run_ablate(args: argparse.Namespace) -> int:
    from edgenavmamba.ablate import run_study

    path = run_study(args.config, args.only, not args.no_train, args.nav_episodes, out=args.out, plot=args.plot or None)
    print(f"wrote {path}")
    return 0


# --------------------------------------------------------------------------------------------
# navigate
# --------------------------------------------------------------------------------------------
SCENARIO_CHOICES = ("one_box", "two_boxes", "three_boxes")


def _add_navigate_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("action", nargs="?", choices=["train"], help="train a policy instead of running one")
    parser.add_argument("--scenario", choices=SCENARIO_CHOICES, default="three_boxes")
    parser.add_argument(
        "--policy",
        default=None,
        help="an SB3 policy .zip (default: runs/nav/SCENARIO/policy.zip, else the shipped one)",
    )
    parser.add_argument(
        "--detector",
        default=None,
        help="oracle (simulator boxes), onnx:PATH (exported detector) or ckpt:PATH "
        f"(default: onnx: with {DETECTOR_HELP})",
    )
    parser.add_argument("--episodes", type=positive_int, default=200)
    parser.add_argument("--seed", type=int, default=100_000, help="first episode seed (held out from training)")
    parser.add_argument("--image-size", type=int, default=None, help="render size (default 96; 224 with a detector)")
    parser.add_argument("--video", default=None, help="write a GIF of a successful episode here")
    parser.add_argument("--workers", type=positive_int, default=1, help="episode processes (same result for any)")
    parser.add_argument(
        "--stochastic", action="store_true", help="sample actions (seeded per episode) instead of the argmax"
    )
    parser.add_argument(
        "--wrong-box-ends", choices=["reach", "contact"], default="reach",
        help="a wrong box ends an episode at the goal's reach radius (the paper) or only on contact",
    )  # fmt: skip
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--config", default=None, help="train: a nav config (default nav/SCENARIO.yaml)")
    parser.add_argument("--out", default=None, help="train: output folder (default runs/nav/SCENARIO)")
    parser.add_argument("--total-timesteps", type=int, default=None, help="train: override the config")
    parser.add_argument("--export-onnx", default=None, help="write the policy's action logits as ONNX here")


def default_policy(scenario: str) -> Path:
    """This directory's ``runs/nav/SCENARIO/policy.zip`` if there is one, else the shipped policy."""
    local = Path("runs/nav") / scenario / "policy.zip"
    return local if local.exists() else policy_zip(scenario)


def _run_navigate(args: argparse.Namespace) -> int:
    from edgenavmamba.navigation.config import load_nav_config

    if args.action == "train":
        from dataclasses import replace

        from edgenavmamba.navigation.train import train_policy

        config = load_nav_config(args.config or f"nav/{args.scenario}.yaml")
        if args.total_timesteps is not None:
            config = replace(config, total_timesteps=args.total_timesteps)
        path = train_policy(config, args.out or f"runs/nav/{config.scenario}")
        print(f"wrote {path}")
        return 0
    from edgenavmamba.navigation.rollout import EpisodeSetup, format_summary, run_episodes_parallel

    policy_path = args.policy or default_policy(args.scenario)
    if args.export_onnx:
        from edgenavmamba.navigation.train import export_policy_onnx, load_policy

        print(f"wrote {export_policy_onnx(load_policy(policy_path), args.export_onnx)}")
        return 0
    detector = args.detector or f"onnx:{DEFAULT_DETECTOR}"
    size = args.image_size or (96 if detector == "oracle" else 224)
    setup = EpisodeSetup(str(policy_path), args.scenario, detector, size, args.wrong_box_ends)
    result = run_episodes_parallel(setup, args.episodes, args.seed, args.workers, args.video,
                                   deterministic=not args.stochastic)  # fmt: skip
    result = {"scenario": args.scenario, "detector": detector, "stochastic": args.stochastic,
              "wrong_box_ends": args.wrong_box_ends, **result}  # fmt: skip
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        shown = detector if args.detector else f"the shipped detector ({DEFAULT_DETECTOR.name})"  # no machine path
        print(f"{args.scenario} with {shown}: success {result['success_rate']:.1%} over {args.episodes} "
              f"episodes (seeds from {args.seed}), mean {result['mean_steps']:.1f} steps")  # fmt: skip
        print(format_summary(result))
    return 0


def predict_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="edgenav predict",
        description="Detect boxes in an image, a folder of images or a video; "
        "write annotated images and predictions.json. (Without --source: LightningCLI's predict.)",
    )
    parser.add_argument(
        "--weights",
        default=str(DEFAULT_DETECTOR),
        help=f"a .ckpt from edgenav fit, or an exported .onnx (default: {DETECTOR_HELP})",
    )
    parser.add_argument("--source", required=True, help="an image, a folder of images, or a video file")
    parser.add_argument("--out", default="runs/predict", help="output folder (default runs/predict)")
    parser.add_argument("--image-size", type=int, default=None, help="default: the ONNX input's, or 224")
    parser.add_argument("--conf", type=float, default=0.25, help="confidence threshold (paper: 0.25)")
    parser.add_argument("--iou", type=float, default=0.45, help="NMS IoU threshold (paper: 0.45)")
    return parser


def _run_predict(argv: Sequence[str]) -> int:
    from edgenavmamba.predict import predict

    args = predict_parser().parse_args(argv)
    path = predict(args.weights, args.source, args.out, args.image_size, args.conf, args.iou)
    print(f"wrote {path} and annotated images in {path.parent / 'annotated'}")
    return 0


# --------------------------------------------------------------------------------------------
# dispatcher
# --------------------------------------------------------------------------------------------
Command = tuple[str, Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], int]]

COMMANDS: dict[str, Command] = {
    "info": ("print params, size and MACs of a registered model", _add_info_args, _run_info),
    "dataset": ("generate, preview and check YOLO-format detection data", _add_dataset_args, _run_dataset),
    "evaluate": ("mAP of a checkpoint or an ONNX export on a YOLO folder", _add_evaluate_args, _run_evaluate),
    "export": ("export a checkpoint to ONNX (parity-checked) or torch.export", _add_export_args, _run_export),
    "navigate": ("run (or train) a PPO goal-navigation policy in MiniWorld", _add_navigate_args, _run_navigate),
    "ablate": ("train and measure every variant of an ablation study", _add_ablate_args, _run_ablate),
    "run": ("run detector + policy ONNX on frames: one action per frame (no torch)", _add_run_args, _run_run),
    "bench": ("edge figures: latency, CPU time, size, MACs, power; fp32 / int8", _add_bench_args, _run_bench),
}


def _user_error_in_chain(error: BaseException) -> EdgeNavError | None:
    seen = set()
    while error is not None and id(error) not in seen:
        if isinstance(error, EdgeNavError):
            return error
        seen.add(id(error))
        error = error.__cause__ or error.__context__
    return None


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="edgenav",
        description="EdgeNavMamba: Mamba object detection and box-state navigation for edge robots.",
    )
    parser.add_argument("--version", action="version", version=f"edgenav {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, help_text in LIGHTNING_COMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    for name, (help_text, add_args, _run) in COMMANDS.items():
        add_args(sub.add_parser(name, help=help_text, description=help_text))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if argv[:1] == ["predict"] and any(a == "--source" or a.startswith("--source=") for a in argv):
            return _run_predict(argv[1:])
        if argv and argv[0] in LIGHTNING_COMMANDS:
            return run_lightning(argv)
        parser = build_parser()
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help()
            return 0
        return COMMANDS[args.command][2](args)
    except EdgeNavError as error:
        print(f"edgenav: error: {error}", file=sys.stderr)
        return 2
    except argparse.ArgumentError as error:
        configs = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a in ("--config", "-c")]
        where = f" (config: {', '.join(configs)})" if configs else ""
        hint = f"; see edgenav {argv[0]} --help or --print_config" if argv else ""
        print(f"edgenav: error: {config_error_line(error)}{where}{hint}", file=sys.stderr)
        return 2
    except Exception as error:
        # LightningCLI / jsonargparse wrap errors raised while building the model or data.
        user_error = _user_error_in_chain(error)
        if user_error is None:
            raise
        print(f"edgenav: error: {user_error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("edgenav: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
