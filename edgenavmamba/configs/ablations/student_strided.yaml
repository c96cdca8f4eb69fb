# Ablation overlay: the student with strided scans in stages 1-3 (EfficientVMamba's ES2D), trained
# from ground truth only like the shipped student (student_no_kd): each token is scanned once there,
# not four times, for the edge latency budget.
#   edgenav fit --config configs/student.yaml --config configs/ablations/student_strided.yaml
trainer:
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args: {save_dir: runs, name: student_strided}
    - class_path: lightning.pytorch.loggers.TensorBoardLogger
      init_args: {save_dir: runs, name: student_strided}
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args: {dirpath: runs/student_strided/checkpoints, filename: best, monitor: val/map50_95, mode: max, save_last: true}
    - class_path: lightning.pytorch.callbacks.LearningRateMonitor
    - class_path: lightning.pytorch.callbacks.Timer  # fitting time, kept across resumes
      init_args: {interval: epoch}
    - class_path: edgenavmamba.training.callbacks.ExportCallback
      init_args: {dirpath: runs/student_strided/export}
model:
  class_path: edgenavmamba.training.DetectorModule
  init_args:
    model: edgenavmamba_student_strided
    class_names: [red, blue, black]
    lr: 1.0e-4
