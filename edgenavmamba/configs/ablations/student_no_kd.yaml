# Ablation overlay: the student trained from ground truth only (no teacher).
#   edgenav fit --config configs/student.yaml --config configs/ablations/student_no_kd.yaml
trainer:
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args: {save_dir: runs, name: student_no_kd}
    - class_path: lightning.pytorch.loggers.TensorBoardLogger
      init_args: {save_dir: runs, name: student_no_kd}
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint  # best.ckpt: the best epoch on val
      init_args: {dirpath: runs/student_no_kd/checkpoints, filename: best, monitor: val/map50_95, mode: max}
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint  # last.ckpt: every epoch, to resume from
      init_args: {dirpath: runs/student_no_kd/checkpoints, filename: last, enable_version_counter: false}
    - class_path: lightning.pytorch.callbacks.LearningRateMonitor
    - class_path: lightning.pytorch.callbacks.Timer  # fitting time, kept across resumes
      init_args: {interval: epoch}
    - class_path: edgenavmamba.training.callbacks.ExportCallback
      init_args: {dirpath: runs/student_no_kd/export}
model:
  class_path: edgenavmamba.training.DetectorModule
  init_args:
    model: edgenavmamba_student
    class_names: [red, blue, black]
    lr: 1.0e-4
