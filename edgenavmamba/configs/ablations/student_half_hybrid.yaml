# Ablation overlay: the strided ELU + 1 student with stage 1's first block conv-only and its
# second block kept (half of student_hybrid's cut), trained from ground truth only like the
# shipped students.
#   edgenav fit --config configs/student.yaml --config configs/ablations/student_half_hybrid.yaml
trainer:
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args: {save_dir: runs, name: student_half_hybrid}
    - class_path: lightning.pytorch.loggers.TensorBoardLogger
      init_args: {save_dir: runs, name: student_half_hybrid}
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args: {dirpath: runs/student_half_hybrid/checkpoints, filename: best, monitor: val/map50_95, mode: max, save_last: true}
    - class_path: lightning.pytorch.callbacks.LearningRateMonitor
    - class_path: lightning.pytorch.callbacks.Timer  # fitting time, kept across resumes
      init_args: {interval: epoch}
    - class_path: edgenavmamba.training.callbacks.ExportCallback
      init_args: {dirpath: runs/student_half_hybrid/export}
model:
  class_path: edgenavmamba.training.DetectorModule
  init_args:
    model: edgenavmamba_student_strided
    model_kwargs: {delta_activation: elu_plus_one, use_ssm: [[false, true], true, true, true]}
    class_names: [red, blue, black]
    lr: 1.0e-4
