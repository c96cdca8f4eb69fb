"""YOLO-format detection folders (the format Ultralytics and Roboflow export), read strictly.

Layout::

    root/
      data.yaml                 names: [red, blue, black]   (train: images/train, val: images/val)
      images/{train,val,test}/*.png|jpg
      labels/{train,val,test}/*.txt  one line per object: class cx cy w h, normalised to [0, 1]

``test`` is optional: a held-out split that training never reads (``edgenav test`` and
``edgenav evaluate --split test`` report on it).

An image without a label file, or with an empty one, is a background image. Every problem is
reported with its file (and line); nothing is silently dropped or clamped.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from edgenavmamba.edge.sources import IMAGE_SUFFIXES, read_image
from edgenavmamba.errors import EdgeNavError

SPLITS = ("train", "val")
#: Splits read when present; a missing one is not a problem.
OPTIONAL_SPLITS = ("test",)
#: Labels may overshoot [0, 1] by float rounding only.
EDGE_TOLERANCE = 1e-6


class DatasetError(EdgeNavError):
    """A dataset that cannot be used as it is."""


@dataclass(frozen=True)
class Problem:
    path: Path
    message: str
    line: int | None = None

    def __str__(self) -> str:
        where = f"{self.path}:{self.line}" if self.line is not None else str(self.path)
        return f"{where}: {self.message}"


@dataclass
class Sample:
    """One image and its label file (None: a background image)."""

    image: Path
    label: Path | None


@dataclass
class YoloDataset:
    root: Path
    names: list[str]
    splits: dict[str, list[Sample]]
    problems: list[Problem] = field(default_factory=list)


def load_names(data_yaml: Path) -> list[str]:
    try:
        config = yaml.safe_load(data_yaml.read_text())
    except (OSError, yaml.YAMLError) as error:
        raise DatasetError(f"{data_yaml}: cannot read it as YAML ({error})") from error
    names = config.get("names") if isinstance(config, dict) else None
    if isinstance(names, dict):
        names = [names[k] for k in sorted(names)]
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise DatasetError(f"{data_yaml}: needs 'names', a list of class names (e.g. names: [red, blue, black])")
    return names


def _split_dirs(root: Path, config: dict, split: str) -> tuple[Path, Path]:
    images = root / str(config.get(split, f"images/{split}"))
    parts = list(images.relative_to(root).parts) if images.is_relative_to(root) else list(images.parts)
    labels = root.joinpath(*["labels" if p == "images" else p for p in parts])
    return images, labels


def open_dataset(path: str | Path, names: list[str] | None = None) -> YoloDataset:
    """Open a YOLO folder (or its ``data.yaml``) and pair images with labels, noting every problem.

    Orphan label files and empty splits are problems; a missing label file is a background image.
    """
    path = Path(path)
    if not path.exists():
        raise DatasetError(
            f"{path}: no such file or folder; pass a YOLO dataset folder or its data.yaml, or make the MiniWorld "
            f"Shapes set there (about a minute): edgenav dataset generate --out {path} --workers 2"
        )
    data_yaml = path if path.is_file() else path / "data.yaml"
    root = data_yaml.parent
    config: dict = {}
    if data_yaml.exists():
        config = yaml.safe_load(data_yaml.read_text()) or {}
        names = names or load_names(data_yaml)
        if isinstance(config.get("path"), str) and config["path"] not in ("", "."):
            root = root / config["path"]
    elif names is None:
        raise DatasetError(f"{root}: no data.yaml; add one with 'names: [...]' or pass the class names")
    dataset = YoloDataset(root=root, names=list(names), splits={})
    for split in SPLITS + OPTIONAL_SPLITS:
        image_dir, label_dir = _split_dirs(root, config, split)
        if split in OPTIONAL_SPLITS and not image_dir.is_dir():
            continue
        found = image_dir.glob("*") if image_dir.is_dir() else []
        images = sorted(p for p in found if p.suffix.lower() in IMAGE_SUFFIXES)
        stems = {p.stem for p in images}
        samples = []
        for image in images:
            label = label_dir / f"{image.stem}.txt"
            samples.append(Sample(image, label if label.exists() else None))
        if label_dir.is_dir():
            for label in sorted(label_dir.glob("*.txt")):
                if label.stem not in stems:
                    dataset.problems.append(Problem(label, f"label file has no image in {image_dir}"))
        if not images:
            dataset.problems.append(Problem(image_dir, f"the {split} split has no images"))
        dataset.splits[split] = samples
    return dataset


def parse_labels(path: Path, num_classes: int) -> tuple[np.ndarray, list[Problem]]:
    """``(n, 5)`` array of ``class cx cy w h`` and the problems found; bad lines are left out."""
    problems: list[Problem] = []
    rows = []
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as error:
        return np.zeros((0, 5), np.float32), [Problem(path, f"cannot read label file ({error})")]
    for number, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        if len(fields) != 5:
            problems.append(Problem(path, f"expected 5 fields 'class cx cy w h', got {len(fields)}", number))
            continue
        try:
            values = [float(f) for f in fields]
        except ValueError:
            problems.append(Problem(path, f"non-numeric field in {line.strip()!r}", number))
            continue
        if not all(math.isfinite(v) for v in values):
            problems.append(Problem(path, f"non-finite value in {line.strip()!r}", number))
            continue
        class_id, cx, cy, w, h = values
        if class_id != int(class_id) or not 0 <= class_id < num_classes:
            problems.append(Problem(path, f"class id {fields[0]} is not in 0..{num_classes - 1}", number))
            continue
        if w <= 0 or h <= 0:
            problems.append(Problem(path, f"zero-size box (w={w:g}, h={h:g})", number))
            continue
        edges = (cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)
        if any(v < -EDGE_TOLERANCE or v > 1 + EDGE_TOLERANCE for v in (cx, cy, w, h, *edges)):
            problems.append(Problem(path, f"coordinates outside [0, 1] in {line.strip()!r}", number))
            continue
        rows.append(values)
    return np.asarray(rows, np.float32).reshape(-1, 5), problems


@dataclass
class DatasetReport:
    """What :func:`check_dataset` found."""

    root: Path
    names: list[str]
    images: dict[str, int]
    backgrounds: dict[str, int]
    objects: dict[str, dict[str, int]]
    box_sizes: dict[str, float]
    problems: list[Problem]

    def to_dict(self) -> dict:
        return {
            "root": str(self.root),
            "names": self.names,
            "images": self.images,
            "backgrounds": self.backgrounds,
            "objects": self.objects,
            "box_sizes": self.box_sizes,
            "problems": [str(p) for p in self.problems],
        }


def check_dataset(dataset: YoloDataset, decode_images: bool = True) -> DatasetReport:
    """Count images, backgrounds and objects per class and split; collect every problem."""
    problems = list(dataset.problems)
    images, backgrounds, objects = {}, {}, {}
    sides = []
    for split, samples in dataset.splits.items():
        counts: Counter[str] = Counter()
        empty = 0
        for sample in samples:
            if decode_images and read_image(sample.image) is None:
                problems.append(Problem(sample.image, "corrupt or unreadable image"))
            labels = np.zeros((0, 5), np.float32)
            if sample.label is not None:
                labels, found = parse_labels(sample.label, len(dataset.names))
                problems.extend(found)
            empty += len(labels) == 0
            counts.update(dataset.names[int(c)] for c in labels[:, 0])
            sides.extend(np.sqrt(labels[:, 3] * labels[:, 4]).tolist())
        images[split] = len(samples)
        backgrounds[split] = empty
        objects[split] = {name: counts.get(name, 0) for name in dataset.names}
    box_sizes = {}
    if sides:
        q = np.percentile(sides, [0, 5, 50, 95, 100])
        box_sizes = dict(zip(("min", "p5", "median", "p95", "max"), (round(float(v), 4) for v in q), strict=True))
    return DatasetReport(dataset.root, dataset.names, images, backgrounds, objects, box_sizes, problems)


def format_report(report: DatasetReport, max_problems: int = 50) -> str:
    lines = [f"dataset {report.root}  classes: {', '.join(report.names)}"]
    header = f"{'split':8s} {'images':>7s} {'background':>11s} " + " ".join(f"{n:>8s}" for n in report.names)
    lines.append(header)
    for split in report.images:
        counts = " ".join(f"{report.objects[split][n]:>8d}" for n in report.names)
        lines.append(f"{split:8s} {report.images[split]:>7d} {report.backgrounds[split]:>11d} {counts}")
    if report.box_sizes:
        sizes = ", ".join(f"{k} {v:.3f}" for k, v in report.box_sizes.items())
        lines.append(f"box size sqrt(w*h), fraction of the image: {sizes}")
    if report.problems:
        lines.append(f"{len(report.problems)} problem(s):")
        lines.extend(f"  {p}" for p in report.problems[:max_problems])
        if len(report.problems) > max_problems:
            lines.append(f"  ... and {len(report.problems) - max_problems} more")
    else:
        lines.append("no problems found")
    return "\n".join(lines)


def write_data_yaml(root: Path, names: list[str], test: bool = False) -> Path:
    path = root / "data.yaml"
    splits = {"train": "images/train", "val": "images/val", **({"test": "images/test"} if test else {})}
    text = yaml.safe_dump({"path": ".", **splits, "nc": len(names), "names": list(names)}, sort_keys=False)
    path.write_text(text)
    return path


def format_label_lines(rows: list[tuple[int, float, float, float, float]]) -> str:
    """YOLO label text for ``(class, cx, cy, w, h)`` rows, six decimals (byte-stable)."""
    return "".join(f"{c} {cx:.6f} {cy:.6f} {w:.6f} {h:.6f}\n" for c, cx, cy, w, h in rows)
