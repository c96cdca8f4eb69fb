# Overlay: the converging recipe of configs/edge_student.yaml, for any detector config (the
# teacher, the paper's student, with or without KD): AdamW 1e-3, weight decay 0.05, 1 warm-up
# epoch then a per-step cosine to 5%, and the ramped EMA of the weights (validated, checkpointed
# and exported). Augmentation is the data module's default. The model and its loss stay the base
# config's. It keeps lr 1e-3, the rate the KD study (recipes/kd.yaml) compares against through
# recipes/edge_student_seeds.yaml; edge_student.yaml has since moved to 2e-3.
#   edgenav fit --config configs/teacher.yaml --config configs/recipes/converging.yaml --trainer.max_epochs 12
trainer:
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args: {save_dir: runs, name: converging}
    - class_path: lightning.pytorch.loggers.TensorBoardLogger
      init_args: {save_dir: runs, name: converging}
  callbacks:
    - class_path: edgenavmamba.training.callbacks.WarmupEMA
      init_args: {decay: 0.998, warmup_steps: 300}
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint  # best.ckpt: the best epoch on val
      init_args: {dirpath: runs/converging/checkpoints, filename: best, monitor: val/map50_95, mode: max}
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint  # last.ckpt: every epoch, to resume from
      init_args: {dirpath: runs/converging/checkpoints, filename: last, enable_version_counter: false}
    - class_path: lightning.pytorch.callbacks.LearningRateMonitor
    - class_path: lightning.pytorch.callbacks.Timer  # fitting time, kept across resumes
      init_args: {interval: epoch}
    - class_path: edgenavmamba.training.callbacks.ExportCallback
      init_args: {dirpath: runs/converging/export, formats: [onnx]}
model:
  init_args:
    optimizer: adamw
    lr: 1.0e-3
    weight_decay: 0.05
    lr_schedule: cosine
    warmup_epochs: 1.0
    min_lr_ratio: 0.05
