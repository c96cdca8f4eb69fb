"""Project YAML files (nav configs, ablation studies) read strictly into dataclasses.

An unknown key is an error that names the file and the known keys; a bare name such as
``nav/three_boxes.yaml`` resolves to the config shipped with the package.
"""

from __future__ import annotations

import types
import typing
from dataclasses import fields
from pathlib import Path
from typing import Any

import yaml

from edgenavmamba.errors import EdgeNavError

CONFIG_DIR = Path(__file__).resolve().parent / "configs"


def _fits(value: Any, hint: Any) -> bool:
    """Whether a YAML value fits a field's type hint (YAML lists stand for tuples)."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is Any:
        return True
    if origin in (typing.Union, types.UnionType):
        return any(_fits(value, a) for a in args)
    if hint is type(None):
        return value is None
    if origin in (list, tuple):
        return isinstance(value, (list, tuple)) and all(_fits(v, args[0]) for v in value) if args else True
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, hint) if isinstance(hint, type) else True


def build_dataclass(cls: type, values: dict, where: str) -> Any:
    """``cls(**values)``, recursing into nested dataclass fields; unknown keys and values of the
    wrong type raise."""
    if not isinstance(values, dict):
        raise EdgeNavError(f"{where}: expected a mapping, got {type(values).__name__}")
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise EdgeNavError(f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(known)}")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for name, value in values.items():
        default = known[name].default_factory() if callable(known[name].default_factory) else None
        if default is not None and hasattr(default, "__dataclass_fields__"):
            if not isinstance(value, dict):
                raise EdgeNavError(f"{where}: '{name}' must be a mapping")
            value = build_dataclass(type(default), value, f"{where}: {name}")
        elif not _fits(value, hints[name]):
            hint = getattr(hints[name], "__name__", None) or str(hints[name]).replace("typing.", "")
            raise EdgeNavError(f"{where}: '{name}' must be {hint}, got {value!r}")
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
    except (OSError, UnicodeDecodeError) as error:
        raise EdgeNavError(f"{path}: cannot read it as a YAML file ({type(error).__name__})") from error
    if not isinstance(values, dict):
        raise EdgeNavError(f"{path}: expected a mapping of keys, got {type(values).__name__}")
    return values, path
