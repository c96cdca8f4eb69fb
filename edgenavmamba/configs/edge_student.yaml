# The edge student (edgenavmamba_student_dfl, what `edgenav run` deploys: no SSM branch, the head
# on the stride-4 grid, each box side a distribution over 16 bins), trained from labels with the
# converging recipe at lr 2e-3 (the best of recipes/study.yaml's lr sweep, and 3 seeds at 24 epochs
# in recipes/leads.yaml): AdamW, weight decay 0.05, 1 warm-up epoch then a per-step cosine to 5%,
# an EMA of the weights with a ramped decay (validated, checkpointed and exported), box-aware
# augmentation, and copy-paste of small boxes (lead_copy_paste in recipes/leads.yaml: the far
# boxes it misses). The recipe studies ran it on edgenavmamba_student_hybrid without copy-paste,
# this file's recipe until the no-SSM stride-4 student, then copy-paste, then the DFL head beat it
# (recipes/leads.yaml, lead_dfl); their rows pin the variant and copy-paste.
# 24 epochs take about 60 minutes alone on a 2-core AMD EPYC (timed in docs/ablations.md).
#   edgenav fit --config configs/edge_student.yaml
#   edgenav test --config configs/edge_student.yaml --ckpt_path runs/edge_student/checkpoints/best.ckpt
seed_everything: 0
trainer:
  max_epochs: 24
  accelerator: auto
  devices: 1
  log_every_n_steps: 10
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args: {save_dir: runs, name: edge_student}
    - class_path: lightning.pytorch.loggers.TensorBoardLogger
      init_args: {save_dir: runs, name: edge_student}
  callbacks:
    - class_path: edgenavmamba.training.callbacks.WarmupEMA
      init_args: {decay: 0.998, warmup_steps: 300}
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint  # best.ckpt: the best epoch on val
      init_args: {dirpath: runs/edge_student/checkpoints, filename: best, monitor: val/map50_95, mode: max}
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint  # last.ckpt: every epoch, to resume from
      init_args: {dirpath: runs/edge_student/checkpoints, filename: last, enable_version_counter: false}
    - class_path: lightning.pytorch.callbacks.LearningRateMonitor
    - class_path: lightning.pytorch.callbacks.Timer  # fitting time, kept across resumes
      init_args: {interval: epoch}
    - class_path: edgenavmamba.training.callbacks.ExportCallback
      init_args: {dirpath: runs/edge_student/export, formats: [onnx]}
model:
  class_path: edgenavmamba.training.DetectorModule
  init_args:
    model: edgenavmamba_student_dfl
    class_names: [red, blue, black]
    optimizer: adamw
    lr: 2.0e-3
    weight_decay: 0.05
    lr_schedule: cosine
    warmup_epochs: 1.0
    min_lr_ratio: 0.05
data:
  class_path: edgenavmamba.data.datamodule.YoloDataModule
  init_args:
    data: data/shapes
    image_size: 224
    batch_size: 32
    num_workers: 2
    copy_paste: 0.5  # half the images get 1-3 shrunk copies of their own boxes (SmallBoxCopyPaste)
