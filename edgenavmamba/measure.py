"""Measurement helpers shared by the benchmarks: latency statistics and result files.

Result files carry the command, the git commit, the date and the machine, so every table in the
README can be traced back to the run that produced it.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import os
import platform
import shlex
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # matplotlib loads only when a figure is saved
    from matplotlib.figure import Figure


def latency_stats(fn: Callable[[], object], repeats: int = 50, warmup: int = 5) -> dict[str, float]:
    """Wall and CPU time per call of ``fn``, in milliseconds."""
    for _ in range(warmup):
        fn()
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    wall_ms, cpu_ms = np.asarray(wall) * 1e3, np.asarray(cpu) * 1e3
    return {
        "p50_ms": float(np.percentile(wall_ms, 50)),
        "p90_ms": float(np.percentile(wall_ms, 90)),
        "mean_ms": float(wall_ms.mean()),
        "cpu_ms": float(cpu_ms.mean()),
        "repeats": repeats,
    }


def round_robin(
    runners: dict[str, Callable[[], object]], repeats: int, warmup: int = 3, progress: bool = False
) -> dict[str, dict[str, float]]:
    """Time every runner in turn, ``repeats`` rounds, so that the machine's noise falls on all alike.

    The order rotates by one each round, so that every runner takes every place in the round
    equally often and none always runs after the same one.

    Per runner: wall-clock p50 / p90 / mean and mean CPU time of the process (all its threads) per
    call, in milliseconds.
    """
    if not runners:
        return {}
    for fn in runners.values():
        for _ in range(warmup):
            fn()
    wall: dict[str, list[float]] = {key: [] for key in runners}
    cpu: dict[str, list[float]] = {key: [] for key in runners}
    rounds = range(repeats)
    if progress:
        from tqdm import tqdm

        rounds = tqdm(rounds, desc="timing rounds", leave=False, disable=None)  # None: only on a terminal
    order = list(runners.items())
    for index in rounds:
        shift = index % len(order)
        for key, fn in order[shift:] + order[:shift]:
            t0, c0 = time.perf_counter(), time.process_time()
            fn()
            wall[key].append((time.perf_counter() - t0) * 1e3)
            cpu[key].append((time.process_time() - c0) * 1e3)
    return {
        key: {
            "p50_ms": float(np.percentile(wall[key], 50)),
            "p90_ms": float(np.percentile(wall[key], 90)),
            "mean_ms": float(np.mean(wall[key])),
            "cpu_ms": float(np.mean(cpu[key])),
            "repeats": repeats,
        }
        for key in runners
    }


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _installed_version(*distributions: str) -> str | None:
    """The version of the first installed distribution of ``distributions``, read without importing it."""
    from importlib import metadata

    for name in distributions:
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return None


def machine_info() -> dict[str, object]:
    info: dict[str, object] = {
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
    }
    # Versions from the installed metadata: importing torch just to read its version would make every
    # result file pull torch in (the edge runtime runs without it).
    for module, distributions in (("torch", ("torch",)), ("onnxruntime", ("onnxruntime", "onnxruntime-gpu")),
                                  ("numpy", ("numpy",))):  # fmt: skip
        version = _installed_version(*distributions)
        if version is not None:
            info[module] = version
    return info


def git_commit() -> str:
    """HEAD's hash, with ``-dirty`` when the work tree differs from it (new files included)."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain"], capture_output=True, text=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("-dirty" if dirty else "")


def short_commit(commit: str) -> str:
    """A recorded commit as people read it: 12 hex digits, keeping a ``-dirty`` mark."""
    return commit[:12] + ("-dirty" if commit.endswith("-dirty") else "")


def repo_root() -> Path:
    """The git toplevel of the current directory, else the current directory."""
    try:
        top = subprocess.run(["git", "rev-parse", "--show-toplevel"], capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return Path.cwd()
    return Path(top.stdout.strip() or Path.cwd())


def repo_relative(value: str, root: str | os.PathLike | None = None) -> str:
    """``value`` relative to ``root`` (default :func:`repo_root`) when it is an absolute path inside it,
    else unchanged; ``--option=PATH`` has its path made relative."""
    if value.startswith("-") and "=" in value:
        option, rest = value.split("=", 1)
        return f"{option}={repo_relative(rest, root)}"
    if not os.path.isabs(value):
        return value
    root = Path(repo_root() if root is None else root)
    # The checkout may be reached through a link: compare the real paths too.
    for path in dict.fromkeys([Path(os.path.normpath(value)), Path(os.path.realpath(value))]):
        for base in dict.fromkeys([root, root.resolve()]):
            if path.is_relative_to(base):
                return path.relative_to(base).as_posix() or "."
    return value


def recorded_command(argv: Sequence[str] | None = None, root: str | os.PathLike | None = None) -> str:
    """The command as typed in the repository: ``edgenav ...`` or ``python benchmarks/x.py ...``, with
    paths inside the repository relative to it, so that result files carry no machine's checkout path."""
    argv = list(sys.argv if argv is None else argv)
    root = Path(repo_root() if root is None else root)
    program = argv[0] if argv and argv[0] else "python"
    # A console script's absolute path (the venv's bin/edgenav) says only where this checkout lives.
    if program == "-c":  # Python keeps no copy of the code: say so rather than record a command that cannot rerun
        return shlex.join(["python", "-c", "<inline code, not recorded>", *argv[1:]])
    is_script = program.endswith(".py")
    head = ["python", repo_relative(program, root)] if is_script else [Path(program).name]
    return shlex.join([*head, *(repo_relative(arg, root) for arg in argv[1:])])


def provenance(commit: str | None = None) -> dict:
    """Who made a result: the command, the commit (default: :func:`git_commit` now), the date, the machine."""
    return {
        "command": recorded_command(),
        "commit": commit or git_commit(),
        "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "machine": machine_info(),
    }


def write_results(path: str | os.PathLike, payload: dict, commit: str | None = None) -> Path:
    """Write ``payload`` with provenance to ``path`` atomically (a crash never leaves half a file).

    ``commit`` (default: :func:`git_commit` now) is for scripts that change tracked files, such as
    shipping weights: they read the commit before they write anything.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_json_atomic(path, {**provenance(commit), **payload})


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path beside ``path`` (same name, ``.partial.`` in front, so writers that go by
    the suffix still work); it replaces ``path`` only when the block ends without an error."""
    path = Path(path)
    tmp = path.with_name(f".partial.{path.name}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def save_figure(figure: Figure, out: str | os.PathLike) -> Path:
    """Save a matplotlib figure as PNG through :func:`atomic_output` and close it: a failed
    save never leaves half a picture over the last good one."""
    import matplotlib.pyplot as plt

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(out) as tmp:
        figure.savefig(tmp, format="png")
    plt.close(figure)
    return out


def write_json_atomic(path: str | os.PathLike, payload: object) -> Path:
    """Write ``payload`` as indented JSON through a temporary file, so a crash never leaves half a file."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(suffix=".json", dir=path.parent, prefix=".partial.")
    os.fchmod(fd, 0o644)  # mkstemp's 0600 would follow the file into the package
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(payload, f, indent=2)
            f.write("\n")
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)
    return path
