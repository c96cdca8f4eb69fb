"""Project YAML files (nav configs, ablation studies) read strictly into dataclasses.

An unknown key is an error that names the file and the known keys; a bare name such as
``nav/three_boxes.yaml`` resolves to the config shipped with the package.
"""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Any

import yaml

from edgenavmamba.errors import EdgeNavError

CONFIG_DIR = Path(__file__).resolve().parent / "configs"


def build_dataclass(cls: type, values: dict, where: str) -> Any:
    """``cls(**values)``, recursing into nested dataclass fields; unknown keys raise."""
    if not isinstance(values, dict):
        raise EdgeNavError(f"{where}: expected a mapping, got {type(values).__name__}")
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise EdgeNavError(f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(known)}")
    kwargs = {}
    for name, value in values.items():
        default = known[name].default_factory() if callable(known[name].default_factory) else None
        if default is not None and hasattr(default, "__dataclass_fields__"):
            if not isinstance(value, dict):
                raise EdgeNavError(f"{where}: '{name}' must be a mapping")
            value = build_dataclass(type(default), value, f"{where}: {name}")
        elif isinstance(known[name].default, tuple) and isinstance(value, list):
            value = tuple(value)  # YAML has no tuples
        kwargs[name] = value
    return cls(**kwargs)


def load_yaml_file(path: str | Path, folder: str | None = None) -> tuple[dict, Path]:
    """The mapping in a YAML file and the file's path; a missing path falls back to the shipped
    config of that name (``folder`` lists the choices in the error)."""
    path = Path(path)
    if not path.exists():
        shipped = CONFIG_DIR / str(path).removeprefix("configs/")
        if not shipped.exists():
            where = CONFIG_DIR / folder if folder else CONFIG_DIR
            choices = ", ".join(sorted(str(p.relative_to(CONFIG_DIR)) for p in where.rglob("*.yaml")))
            raise EdgeNavError(f"{path}: no such config; pass a YAML path or one of: {choices}")
        path = shipped
    try:
        values = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as error:
        raise EdgeNavError(f"{path}: not valid YAML ({error})") from error
    if not isinstance(values, dict):
        raise EdgeNavError(f"{path}: expected a mapping of keys, got {type(values).__name__}")
    return values, path
