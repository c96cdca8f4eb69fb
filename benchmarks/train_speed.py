"""Training step time on this machine: teacher, student and a distillation step, batch 32 at 224.

Use it to plan a run: an epoch of the 5,500-image set is 155 steps.

    python benchmarks/train_speed.py       # writes benchmarks/results/train_speed.json
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

import torch

from edgenavmamba.measure import git_commit, latency_stats, write_results
from edgenavmamba.training import DetectorModule, DistillationModule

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
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=RESULTS / "train_speed.json")
    args = parser.parse_args()
    commit = git_commit()  # the code measured, whatever lands while it runs
    images, targets = synthetic_batch(args.batch_size, args.image_size)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        teacher = DetectorModule(model="edgenavmamba_teacher")
        ckpt = Path(tmp) / "teacher.ckpt"
        torch.save({"state_dict": teacher.state_dict(), "hyper_parameters": dict(teacher.hparams)}, ckpt)
        modules = {
            "teacher": teacher,
            "student (no KD)": DetectorModule(model="edgenavmamba_student"),
            "student (KD)": DistillationModule(teacher_checkpoint=str(ckpt)),
        }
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

            stats = latency_stats(step, repeats=args.repeats, warmup=2)
            rows.append(
                {
                    "run": name,
                    "seconds_per_step": stats["p50_ms"] / 1e3,
                    "minutes_per_epoch": stats["p50_ms"] * 155 / 6e4,
                }
            )
            print(f"{name}: {stats['p50_ms'] / 1e3:.2f} s/step")
    payload = {"benchmark": "train_speed", "batch_size": args.batch_size, "image_size": args.image_size,
               "threads": torch.get_num_threads(), "cpus": os.cpu_count(), "rows": rows}  # fmt: skip
    write_results(args.out, payload, commit=commit)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
