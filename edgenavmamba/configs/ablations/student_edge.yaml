# Ablation overlay: edgenavmamba_student_edge, the strided student with BatchNorm
# for the feature-map LayerNorms and ELU + 1 for softplus, trained from ground truth only like the shipped student
# (student_no_kd): the cheapest graph in onnxruntime; see README, "The edge student".
#   edgenav fit --config configs/student.yaml --config configs/ablations/student_edge.yaml
trainer:
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args: {save_dir: runs, name: student_edge}
    - class_path: lightning.pytorch.loggers.TensorBoardLogger
      init_args: {save_dir: runs, name: student_edge}
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args: {dirpath: runs/student_edge/checkpoints, filename: best, monitor: val/map50_95, mode: max, save_last: true}
    - class_path: lightning.pytorch.callbacks.LearningRateMonitor
    - class_path: lightning.pytorch.callbacks.Timer  # fitting time, kept across resumes
      init_args: {interval: epoch}
    - class_path: edgenavmamba.training.callbacks.ExportCallback
      init_args: {dirpath: runs/student_edge/export}
model:
  class_path: edgenavmamba.training.DetectorModule
  init_args:
    model: edgenavmamba_student_edge
    class_names: [red, blue, black]
    lr: 1.0e-4
