# The KD student (paper Algorithm 1, step 2): L = L_det + 1.0 * L_KD(T = 2) + 0.25 * L_feat,
# from the frozen teacher trained with configs/teacher.yaml.
#   edgenav fit --config configs/student.yaml
seed_everything: 0
trainer:
  max_epochs: 30
  accelerator: auto
  devices: 1
  log_every_n_steps: 10
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args: {save_dir: runs, name: student}
    - class_path: lightning.pytorch.loggers.TensorBoardLogger
      init_args: {save_dir: runs, name: student}
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint  # best.ckpt: the best epoch on val
      init_args: {dirpath: runs/student/checkpoints, filename: best, monitor: val/map50_95, mode: max}
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint  # last.ckpt: every epoch, to resume from
      init_args: {dirpath: runs/student/checkpoints, filename: last, enable_version_counter: false}
    - class_path: lightning.pytorch.callbacks.LearningRateMonitor
    - class_path: lightning.pytorch.callbacks.Timer  # fitting time, kept across resumes
      init_args: {interval: epoch}
    - class_path: edgenavmamba.training.callbacks.ExportCallback
      init_args: {dirpath: runs/student/export}
model:
  class_path: edgenavmamba.training.DistillationModule
  init_args:
    teacher_checkpoint: runs/teacher/checkpoints/best.ckpt
    model: edgenavmamba_student
    class_names: [red, blue, black]
    lambda_kd: 1.0
    temperature: 2.0
    lambda_feat: 0.25
    lr: 1.0e-4
data:
  class_path: edgenavmamba.data.datamodule.YoloDataModule
  init_args:
    data: data/shapes
    image_size: 224
    batch_size: 32
    num_workers: 2
