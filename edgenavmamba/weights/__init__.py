"""The weights shipped with the package (see README.md here), by path.

Only paths: importing this needs nothing beyond the standard library.
"""

from pathlib import Path

WEIGHTS_DIR = Path(__file__).resolve().parent
STUDENT_ONNX = WEIGHTS_DIR / "edgenavmamba_student.onnx"
STUDENT_CKPT = WEIGHTS_DIR / "edgenavmamba_student.ckpt"
TEACHER_ONNX = WEIGHTS_DIR / "edgenavmamba_teacher.onnx"
TEACHER_CKPT = WEIGHTS_DIR / "edgenavmamba_teacher.ckpt"


def detector_files(name: str) -> tuple[Path, Path, Path]:
    """A shipped detector's fp32 ONNX, weights-only checkpoint and int8 ONNX."""
    return WEIGHTS_DIR / f"{name}.onnx", WEIGHTS_DIR / f"{name}.ckpt", WEIGHTS_DIR / f"{name}_int8.onnx"


#: The strided student: the paper's student with strided scans.
STRIDED_STUDENT_ONNX, STRIDED_STUDENT_CKPT, STRIDED_STUDENT_INT8 = detector_files("edgenavmamba_student_strided")
#: The strided student with ELU + 1 for softplus: its accuracy, 6-12% faster.
STRIDED_ELU_STUDENT_ONNX, STRIDED_ELU_STUDENT_CKPT, STRIDED_ELU_STUDENT_INT8 = detector_files(
    "edgenavmamba_student_strided_elu"
)
#: That student with a conv-only stage 1: the fastest, as accurate within seed spread; the one to deploy.
HYBRID_STUDENT_ONNX, HYBRID_STUDENT_CKPT, HYBRID_STUDENT_INT8 = detector_files("edgenavmamba_student_hybrid")
#: The detector every command uses by default (run, navigate, evaluate, predict): the hybrid student.
DEFAULT_DETECTOR = HYBRID_STUDENT_ONNX
#: The hybrid with ReLU and a dense 3x3 head: as fast in fp32, and the one int8 speeds up.
DENSE_HEAD_STUDENT_ONNX, DENSE_HEAD_STUDENT_CKPT, DENSE_HEAD_STUDENT_INT8 = detector_files(
    "edgenavmamba_student_dense_head"
)


def policy_zip(scenario: str) -> Path:
    """The shipped SB3 policy for a scenario."""
    return WEIGHTS_DIR / f"ppo_{scenario}.zip"


def policy_onnx(scenario: str) -> Path:
    """The shipped policy's action logits as ONNX, for the edge runtime."""
    return WEIGHTS_DIR / f"ppo_{scenario}.onnx"
