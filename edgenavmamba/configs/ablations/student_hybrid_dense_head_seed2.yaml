# Ablation overlay: student_hybrid_dense_head again with seed 2 (as student_hybrid_seed2), to
# compare it with the hybrid across seeds.
#   edgenav fit --config configs/student.yaml --config configs/ablations/student_hybrid_dense_head_seed2.yaml
seed_everything: 2
trainer:
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args: {save_dir: runs, name: student_hybrid_dense_head_seed2}
    - class_path: lightning.pytorch.loggers.TensorBoardLogger
      init_args: {save_dir: runs, name: student_hybrid_dense_head_seed2}
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args: {dirpath: runs/student_hybrid_dense_head_seed2/checkpoints, filename: best, monitor: val/map50_95, mode: max, save_last: true}
    - class_path: lightning.pytorch.callbacks.LearningRateMonitor
    - class_path: lightning.pytorch.callbacks.Timer  # fitting time, kept across resumes
      init_args: {interval: epoch}
    - class_path: edgenavmamba.training.callbacks.ExportCallback
      init_args: {dirpath: runs/student_hybrid_dense_head_seed2/export}
model:
  class_path: edgenavmamba.training.DetectorModule
  init_args:
    model: edgenavmamba_student_strided
    model_kwargs: {delta_activation: elu_plus_one, use_ssm: [false, true, true, true], conv_act: relu, head_conv: dense, head_dim: 48}
    class_names: [red, blue, black]
    lr: 1.0e-4
