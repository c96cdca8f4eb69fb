# Ablation overlay: the KD student as edgenavmamba_student_nossm (no SSM branch).
#   edgenav fit --config configs/student.yaml --config configs/ablations/student_nossm.yaml
trainer:
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args: {save_dir: runs, name: student_nossm}
    - class_path: lightning.pytorch.loggers.TensorBoardLogger
      init_args: {save_dir: runs, name: student_nossm}
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint  # best.ckpt: the best epoch on val
      init_args: {dirpath: runs/student_nossm/checkpoints, filename: best, monitor: val/map50_95, mode: max}
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint  # last.ckpt: every epoch, to resume from
      init_args: {dirpath: runs/student_nossm/checkpoints, filename: last, enable_version_counter: false}
    - class_path: lightning.pytorch.callbacks.LearningRateMonitor
    - class_path: lightning.pytorch.callbacks.Timer  # fitting time, kept across resumes
      init_args: {interval: epoch}
    - class_path: edgenavmamba.training.callbacks.ExportCallback
      init_args: {dirpath: runs/student_nossm/export}
model:
  init_args:
    model: edgenavmamba_student_nossm
