"""Training step time on this machine: the teacher, and each student with and without distillation.

Batch 32 at 224, the real losses and optimizer, synthetic images: data loading and validation are
not counted. Use it to plan a run: an epoch of the default set's 4,400 train images is 138 steps.
A distillation step adds the frozen teacher's forward pass to the student's step.

    python benchmarks/train_speed.py       # writes benchmarks/results/train_speed.json
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
from pathlib import Path

import torch

from edgenavmamba.measure import git_commit, round_robin, write_results
from edgenavmamba.training import DetectorModule, DistillationModule
from edgenavmamba.weights import EDGE_STUDENT

RESULTS = Path(__file__).parent / "results"


def synthetic_batch(batch: int, size: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    images = torch.randn(batch, 3, size, size, generator=g)
    targets = []
    for _ in range(batch):
        xy = torch.rand(2, 2, generator=g).sort(0).values.T.reshape(-1)[[0, 2, 1, 3]]
        targets.append({"boxes": xy[None].clamp(0.05, 0.95), "labels": torch.randint(3, (1,), generator=g)})
    return images, targets


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--image-size", type=int, default=224)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--train-images", type=int, default=4400, help="images an epoch steps through")
    parser.add_argument("--out", type=Path, default=RESULTS / "train_speed.json")
    args = parser.parse_args()
    commit = git_commit()  # the code measured, whatever lands while it runs
    images, targets = synthetic_batch(args.batch_size, args.image_size)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        teacher = DetectorModule(model="edgenavmamba_teacher")
        ckpt = Path(tmp) / "teacher.ckpt"
        torch.save({"state_dict": teacher.state_dict(), "hyper_parameters": dict(teacher.hparams)}, ckpt)
        modules = {"teacher": teacher}
        students = {"edge student": EDGE_STUDENT, "paper's student": "edgenavmamba_student"}
        for label, variant in students.items():
            modules[f"{label} (no KD)"] = DetectorModule(model=variant)
            modules[f"{label} (KD)"] = DistillationModule(teacher_checkpoint=str(ckpt), model=variant)
        steps_per_epoch = math.ceil(args.train_images / args.batch_size)
        steps = {}
        for name, module in modules.items():
            module.train()
            optimizer = torch.optim.Adam(module.trainable_parameters(), lr=1e-4)

            def step(module=module, optimizer=optimizer) -> None:
                if isinstance(module, DistillationModule):
                    loss = module.training_step((images, targets), 0)
                else:
                    loss = module.detection_loss(module.model(images), targets, images)["loss"]
                optimizer.zero_grad()
                loss.backward()
                optimizer.step()

            steps[name] = step
        # In turn, round by round: the KD / no KD ratio compares rows, so the host's noise must fall on all.
        stats = round_robin(steps, repeats=args.repeats, warmup=2, progress=True)
        for name, timing in stats.items():
            rows.append(
                {
                    "run": name,
                    "seconds_per_step": timing["p50_ms"] / 1e3,
                    "minutes_per_epoch": timing["p50_ms"] * steps_per_epoch / 6e4,
                }
            )
            print(f"{name}: {timing['p50_ms'] / 1e3:.2f} s/step")
    payload = {"benchmark": "train_speed", "batch_size": args.batch_size, "image_size": args.image_size,
               "threads": torch.get_num_threads(), "cpus": os.cpu_count(), "train_images": args.train_images,
               "rows": rows}  # fmt: skip
    write_results(args.out, payload, commit=commit)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
