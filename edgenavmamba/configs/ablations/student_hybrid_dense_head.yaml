# Ablation overlay: the hybrid student with an int8-friendly head: dense 3x3 convs at 48 channels
# in place of depthwise-separable ones at 96, and ReLU in place of SiLU in the conv layers. ReLU
# folds into onnxruntime's int8 convolutions and the dense convs chain in int8, so the quantized
# head runs without float passes between its layers; the depthwise convs it drops are slower in
# int8 than in float on x86.
#   edgenav fit --config configs/student.yaml --config configs/ablations/student_hybrid_dense_head.yaml
trainer:
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args: {save_dir: runs, name: student_hybrid_dense_head}
    - class_path: lightning.pytorch.loggers.TensorBoardLogger
      init_args: {save_dir: runs, name: student_hybrid_dense_head}
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args: {dirpath: runs/student_hybrid_dense_head/checkpoints, filename: best, monitor: val/map50_95, mode: max, save_last: true}
    - class_path: lightning.pytorch.callbacks.LearningRateMonitor
    - class_path: lightning.pytorch.callbacks.Timer  # fitting time, kept across resumes
      init_args: {interval: epoch}
    - class_path: edgenavmamba.training.callbacks.ExportCallback
      init_args: {dirpath: runs/student_hybrid_dense_head/export}
model:
  class_path: edgenavmamba.training.DetectorModule
  init_args:
    model: edgenavmamba_student_strided
    model_kwargs: {delta_activation: elu_plus_one, use_ssm: [false, true, true, true], conv_act: relu, head_conv: dense, head_dim: 48}
    class_names: [red, blue, black]
    lr: 1.0e-4
