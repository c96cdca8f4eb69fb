"""The weights shipped with the package (see README.md here), by path.

Only paths: importing this needs nothing beyond the standard library.
"""

from pathlib import Path

WEIGHTS_DIR = Path(__file__).resolve().parent


def detector_files(name: str) -> tuple[Path, Path, Path]:
    """A detector's fp32 ONNX, weights-only checkpoint and int8 ONNX (the ones shipped, or not)."""
    return WEIGHTS_DIR / f"{name}.onnx", WEIGHTS_DIR / f"{name}.ckpt", WEIGHTS_DIR / f"{name}_int8.onnx"


#: The edge student's variant: the student without its SSM branch, the head on the stride-4 map,
#: each box side a distribution over bins (DFL).
EDGE_STUDENT = "edgenavmamba_student_dfl"
#: The edge student's fp32 ONNX, weights-only checkpoint and int8 ONNX.
EDGE_STUDENT_ONNX, EDGE_STUDENT_CKPT, EDGE_STUDENT_INT8 = detector_files(EDGE_STUDENT)
#: The detector every command uses by default (run, navigate, evaluate, predict, bench): the edge student.
DEFAULT_DETECTOR = EDGE_STUDENT_ONNX
#: The paper's student and the teacher, as weights-only checkpoints (``edgenav export`` makes ONNX).
STUDENT_CKPT = WEIGHTS_DIR / "edgenavmamba_student.ckpt"
TEACHER_CKPT = WEIGHTS_DIR / "edgenavmamba_teacher.ckpt"
#: The teacher with its head on the edge student's stride-4 grid (weights-only checkpoint).
TEACHER_STRIDE4_CKPT = WEIGHTS_DIR / "edgenavmamba_teacher_stride4.ckpt"
#: The teacher on the stride-4 grid with the edge student's DFL box head: the most accurate shipped detector.
TEACHER_DFL_CKPT = WEIGHTS_DIR / "edgenavmamba_teacher_dfl.ckpt"
#: The shipped teacher for each head grid (stride in pixels): the logit term of KD matches cell for cell.
SHIPPED_TEACHERS = {8: TEACHER_CKPT, 4: TEACHER_DFL_CKPT}


#: The shipped policy that plays each scenario: one policy, trained on three boxes, plays all three
#: (fewer boxes leave their state slots at zero, as boxes out of view do).
SHIPPED_POLICY_FOR = {"one_box": "three_boxes", "two_boxes": "three_boxes", "three_boxes": "three_boxes"}


def policy_zip(scenario: str) -> Path:
    """The shipped SB3 policy that plays a scenario."""
    return WEIGHTS_DIR / f"ppo_{SHIPPED_POLICY_FOR.get(scenario, scenario)}.zip"


def policy_onnx(scenario: str) -> Path:
    """The shipped policy's action logits as ONNX, for the edge runtime."""
    return WEIGHTS_DIR / f"ppo_{SHIPPED_POLICY_FOR.get(scenario, scenario)}.onnx"
