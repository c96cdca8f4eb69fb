# Ablation overlay: the strided ELU + 1 student with a conv-only first stage (no SSM branch at
# 56x56, where the scan costs most; SSM in stages 2-4), trained from ground truth only like the
# shipped students: what the stride-4 scans buy.
#   edgenav fit --config configs/student.yaml --config configs/ablations/student_hybrid.yaml
trainer:
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args: {save_dir: runs, name: student_hybrid}
    - class_path: lightning.pytorch.loggers.TensorBoardLogger
      init_args: {save_dir: runs, name: student_hybrid}
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args: {dirpath: runs/student_hybrid/checkpoints, filename: best, monitor: val/map50_95, mode: max, save_last: true}
    - class_path: lightning.pytorch.callbacks.LearningRateMonitor
    - class_path: lightning.pytorch.callbacks.Timer  # fitting time, kept across resumes
      init_args: {interval: epoch}
    - class_path: edgenavmamba.training.callbacks.ExportCallback
      init_args: {dirpath: runs/student_hybrid/export}
model:
  class_path: edgenavmamba.training.DetectorModule
  init_args:
    model: edgenavmamba_student_strided
    model_kwargs: {delta_activation: elu_plus_one, use_ssm: [false, true, true, true]}
    class_names: [red, blue, black]
    lr: 1.0e-4
