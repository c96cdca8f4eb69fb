# Ablation overlay: the KD student with d_state 4.
#   edgenav fit --config configs/student.yaml --config configs/ablations/student_d4.yaml
trainer:
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args: {save_dir: runs, name: student_d4}
    - class_path: lightning.pytorch.loggers.TensorBoardLogger
      init_args: {save_dir: runs, name: student_d4}
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args: {dirpath: runs/student_d4/checkpoints, filename: best, monitor: val/map50_95, mode: max, save_last: true}
    - class_path: lightning.pytorch.callbacks.LearningRateMonitor
    - class_path: lightning.pytorch.callbacks.Timer  # fitting time, kept across resumes
      init_args: {interval: epoch}
    - class_path: edgenavmamba.training.callbacks.ExportCallback
      init_args: {dirpath: runs/student_d4/export}
model:
  init_args:
    model_kwargs: {d_state: 4, scan_backend: fused}  # the CPU kernel: chunked d_state 4 is too slow to train here
