"""The deployment runtime: detector and policy ONNX files on a robot, with onnxruntime, numpy and OpenCV only.

Nothing here imports torch, Lightning, gymnasium, MiniWorld or Stable-Baselines3 (a test checks it).

Install on a Jetson or a Raspberry Pi 5 (64-bit OS, Python >= 3.10), without the training stack::

    pip install --no-deps edgenavmamba        # or: pip install --no-deps -e . in a checkout
    pip install onnxruntime numpy opencv-python-headless tqdm   # the ``edge`` extra's list
    pip install onnx                          # only to quantize on the device (edgenav export --int8)

``--no-deps`` keeps pip from installing torch and the rest of the training stack (the package's
own dependencies); the second line installs what the runtime needs, the ``edge`` extra of
``pyproject.toml``. On a Jetson, NVIDIA's ``onnxruntime-gpu`` wheel for JetPack may replace
``onnxruntime``; the runtime uses the CPU execution provider. Then::

    edgenav run --source 0 --goal red --json            # camera 0, shipped weights, JSON lines
    edgenav bench --int8 --calib-data DATASET --power jetson

From Python::

    from edgenavmamba.edge import EdgePipeline

    pipeline = EdgePipeline("edgenavmamba_student_dfl.onnx", "ppo_three_boxes.onnx", goal="red")
    pipeline.run(0, on_action=lambda result: robot.drive(result.action_name), max_frames=1000)

Modules: :mod:`~edgenavmamba.edge.preprocess` (resize and normalise per the model card),
:mod:`~edgenavmamba.edge.detector` (detector ONNX -> best box per class),
:mod:`~edgenavmamba.edge.state` (the 18-value ``5n + a`` state), :mod:`~edgenavmamba.edge.policy`
(policy ONNX -> action), :mod:`~edgenavmamba.edge.sources` (image, folder, video, camera),
:mod:`~edgenavmamba.edge.pipeline` (all of it per frame), :mod:`~edgenavmamba.edge.power` (Jetson and
Pi 5 power readers), :mod:`~edgenavmamba.edge.quantize` (int8, needs ``onnx``) and
:mod:`~edgenavmamba.edge.bench` (``edgenav bench``).
"""

from edgenavmamba.edge.detector import OnnxDetector, best_box_per_class
from edgenavmamba.edge.pipeline import EdgePipeline, FrameResult, RunSummary
from edgenavmamba.edge.policy import OnnxPolicy
from edgenavmamba.edge.preprocess import MissingModelCardWarning, Preprocess
from edgenavmamba.edge.sources import frames
from edgenavmamba.edge.state import ACTIONS, CLASS_NAMES, box_state, state_size

__all__ = [
    "ACTIONS",
    "CLASS_NAMES",
    "EdgePipeline",
    "FrameResult",
    "MissingModelCardWarning",
    "OnnxDetector",
    "OnnxPolicy",
    "Preprocess",
    "RunSummary",
    "best_box_per_class",
    "box_state",
    "frames",
    "state_size",
]
