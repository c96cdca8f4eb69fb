"""What a navigation training run (``edgenav navigate train --out RUN``) logged: its success curve,
its PPO wall time and its checkpoints, read back for reports.

A resumed run writes a second TensorBoard log beside the first (``logs/resumed_at_N``); every
reader here merges them.
"""

from __future__ import annotations

from pathlib import Path


def _scalars(run: Path, tag: str) -> list[list]:
    """Each TensorBoard log's events of ``tag`` (one list per log file)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    found = []
    for events in sorted((Path(run) / "logs").rglob("events.out.tfevents.*")):
        accumulator = EventAccumulator(str(events))
        accumulator.Reload()
        if tag in accumulator.Tags()["scalars"]:
            found.append(accumulator.Scalars(tag))
    return found


def training_curve(run: str | Path, until: int | None = None) -> list[tuple[int, float]]:
    """SB3's ``rollout/success_rate`` (the last 100 training episodes) against timesteps."""
    points = {e.step: e.value for events in _scalars(Path(run), "rollout/success_rate") for e in events}
    return sorted((step, value) for step, value in points.items() if until is None or step <= until)


def ppo_wall_seconds(run: str | Path, until: int | None = None) -> float:
    """Training wall time up to ``until`` timesteps (default: all): each log's span of ``time/fps``
    events, plus its first rollout (logged when it ends) at that rollout's speed."""
    total = 0.0
    for logged in _scalars(Path(run), "time/fps"):
        fps = [e for e in logged if until is None or e.step <= until]
        if not fps:
            continue
        rollout = logged[1].step - logged[0].step if len(logged) > 1 else 0  # steps per rollout
        total += fps[-1].wall_time - fps[0].wall_time + rollout / max(fps[0].value, 1.0)
    return total


def checkpoint_at(run: str | Path, timesteps: int) -> Path:
    """The run's first checkpoint at or past ``timesteps`` (``checkpoints/ppo_N_steps.zip``)."""
    from edgenavmamba.errors import EdgeNavError

    found = sorted((Path(run) / "checkpoints").glob("ppo_*_steps.zip"), key=lambda p: int(p.stem.split("_")[1]))
    for path in found:
        if int(path.stem.split("_")[1]) >= timesteps:
            return path
    last = found[-1].name if found else "none"
    raise EdgeNavError(f"{run}: no checkpoint at {timesteps:,} timesteps or later (last: {last}); train longer")


def plot_success_curves(curves: dict[str, list[tuple[int, float]]], out: str | Path, mark: int | None = None) -> Path:
    """Training success (:func:`training_curve`) of several runs against timesteps, as a PNG;
    ``mark`` draws a vertical line at that many timesteps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from edgenavmamba.measure import save_figure

    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=120)
    for name, curve in curves.items():
        ax.plot([t for t, _ in curve], [100 * s for _, s in curve], label=name.replace("_", " "))
    if mark is not None:
        ax.axvline(mark, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("timesteps")
    ax.set_ylabel("success, last 100 training episodes (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return save_figure(fig, out)
