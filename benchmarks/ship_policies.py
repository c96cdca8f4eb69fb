"""Ship trained navigation policies as package data: SB3 zip plus the action-logits ONNX.

    python benchmarks/ship_policies.py --scenarios one_box two_boxes three_boxes
    python benchmarks/ship_policies.py --policy three_boxes=runs/nav/three_boxes_stack8/policy.zip

Saves ``runs/nav/SCENARIO/policy.zip`` (from ``edgenav navigate train``), or the zip that
``--policy SCENARIO=ZIP`` names, as ``edgenavmamba/weights/ppo_SCENARIO.zip`` with a fresh optimizer
(Adam's moments only resume the run; they are two thirds of the file) and exports its ONNX beside
it. Both are written to temporary names and moved into place only when the ONNX argmax agrees with
SB3's ``predict(deterministic=True)`` on 1,000 random states; a failure ships nothing for that
scenario.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from edgenavmamba.measure import atomic_output
from edgenavmamba.navigation.train import export_policy_onnx, load_policy
from edgenavmamba.weights import policy_onnx, policy_zip

ROOT = Path(__file__).resolve().parent.parent


def ship(source: Path, scenario: str) -> int:
    import onnxruntime as ort

    model = load_policy(source)
    # Adam's moments are two thirds of a zip and only resume that run: ship a fresh optimizer
    # (SB3 still loads the zip, and fine-tuning starts Adam over).
    policy = model.policy
    policy.optimizer = policy.optimizer_class(policy.parameters(), lr=policy.optimizer.param_groups[0]["lr"],
                                              **policy.optimizer_kwargs)  # fmt: skip
    with atomic_output(policy_zip(scenario)) as zip_tmp, atomic_output(policy_onnx(scenario)) as onnx_tmp:
        model.save(zip_tmp)
        export_policy_onnx(model, onnx_tmp)
        session = ort.InferenceSession(str(onnx_tmp), providers=["CPUExecutionProvider"])
        size = model.observation_space.shape[0]  # 18, or 18 per state of a stack
        states = np.random.default_rng(0).uniform(0, 1, (1000, size)).astype(np.float32)
        onnx_actions = np.array([session.run(None, {"state": state[None]})[0].argmax() for state in states])
        disagree = int((onnx_actions != model.predict(states, deterministic=True)[0]).sum())
        if disagree:
            print(f"{scenario}: ONNX and SB3 disagree on {disagree} of {len(states)} states; not shipped")
            raise SystemExit(1)
    steps = f"{model.num_timesteps:,} timesteps"
    print(f"{scenario}: shipped {source} as {policy_zip(scenario).name} ({steps}) and its ONNX")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=["one_box", "two_boxes", "three_boxes"])
    parser.add_argument("--runs", type=Path, default=ROOT / "runs" / "nav")
    parser.add_argument("--policy", nargs="+", default=[], metavar="SCENARIO=ZIP", help="ship this zip instead")
    args = parser.parse_args()
    chosen = dict(item.split("=", 1) for item in args.policy)
    for scenario in chosen or args.scenarios:
        ship(Path(chosen.get(scenario, args.runs / scenario / "policy.zip")), scenario)
    return 0


if __name__ == "__main__":
    sys.exit(main())
