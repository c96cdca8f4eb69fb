# The teacher (paper Algorithm 1, step 1): detection loss only.
#   edgenav fit --config configs/teacher.yaml
seed_everything: 0
trainer:
  max_epochs: 30
  accelerator: auto
  devices: 1
  log_every_n_steps: 10
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args: {save_dir: runs, name: teacher}
    - class_path: lightning.pytorch.loggers.TensorBoardLogger
      init_args: {save_dir: runs, name: teacher}
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint  # best.ckpt: the best epoch on val
      init_args: {dirpath: runs/teacher/checkpoints, filename: best, monitor: val/map50_95, mode: max}
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint  # last.ckpt: every epoch, to resume from
      init_args: {dirpath: runs/teacher/checkpoints, filename: last, enable_version_counter: false}
    - class_path: lightning.pytorch.callbacks.LearningRateMonitor
    - class_path: lightning.pytorch.callbacks.Timer  # fitting time, kept across resumes
      init_args: {interval: epoch}
    - class_path: edgenavmamba.training.callbacks.ExportCallback
      init_args: {dirpath: runs/teacher/export, formats: [onnx]}
model:
  class_path: edgenavmamba.training.DetectorModule
  init_args:
    model: edgenavmamba_teacher
    class_names: [red, blue, black]
    lr: 1.0e-4
data:
  class_path: edgenavmamba.data.datamodule.YoloDataModule
  init_args:
    data: data/shapes
    image_size: 224
    batch_size: 32
    num_workers: 2
