# The recipe study: the edge student (configs/edge_student.yaml) trained with the paper's recipe,
# the converging recipe, and the converging recipe with one ingredient removed or changed at a
# time. Every row gets the same short budget (6 epochs: 13-21 min on a 2-core AMD EPYC) and is
# scored on the held-out test split, with recall by box side. The rows were trained at lr 1e-3,
# edge_student.yaml's rate then, so each pins it (the lr rows and recipe_paper change it), and on
# edgenavmamba_student_hybrid, its variant then, which each pins too.
#   edgenav ablate --config recipes/study.yaml --out benchmarks/results/recipes.json --plot docs/recipes.png
#   edgenav ablate --config recipes/study.yaml --only recipe_new recipe_paper ...
# Each run resumes from runs/NAME/checkpoints/last.ckpt; a run with max_epochs done is skipped.
data: data/shapes
max_epochs: 6
split: test
navigate: false
latency_repeats: 50
runs:
  - name: recipe_new
    configs: [edge_student.yaml]
    overrides: &hybrid_lr_1e-3 {model.init_args.model: edgenavmamba_student_hybrid, model.init_args.lr: 1.0e-3, data.init_args.copy_paste: 0.0}
  - name: recipe_paper  # Adam 1e-4, ReduceLROnPlateau on val mAP, no weight decay, no EMA
    configs: [edge_student.yaml]
    overrides:
      model.init_args.model: edgenavmamba_student_hybrid
      model.init_args.optimizer: adam
      model.init_args.lr: 1.0e-4
      model.init_args.weight_decay: 0.0
      model.init_args.lr_schedule: plateau
      model.init_args.warmup_epochs: 0.0
      data.init_args.copy_paste: 0.0
    without_callbacks: [WarmupEMA]
  - name: recipe_no_ema
    configs: [edge_student.yaml]
    overrides: *hybrid_lr_1e-3
    without_callbacks: [WarmupEMA]
  - name: recipe_no_augment
    configs: [edge_student.yaml]
    overrides: {<<: *hybrid_lr_1e-3, data.init_args.augment: false}
  - name: recipe_no_weight_decay
    configs: [edge_student.yaml]
    overrides: {<<: *hybrid_lr_1e-3, model.init_args.weight_decay: 0.0}
  - name: recipe_constant_lr  # no warm-up, no cosine: AdamW at 1e-3 throughout
    configs: [edge_student.yaml]
    overrides: {<<: *hybrid_lr_1e-3, model.init_args.lr_schedule: plateau, model.init_args.lr_patience: 1000}
  - name: recipe_task_aligned  # TOOD / YOLOv8 assignment with CIoU, in place of centre sampling with GIoU
    configs: [edge_student.yaml]
    overrides: {<<: *hybrid_lr_1e-3, model.init_args.assigner: task_aligned, model.init_args.box_loss: ciou}
  - name: recipe_mosaic  # an ingredient added: half the training images a mosaic of four
    configs: [edge_student.yaml]
    overrides: {<<: *hybrid_lr_1e-3, data.init_args.mosaic: 0.5}
  - name: recipe_copy_paste  # an ingredient added: half the training images get 1-3 shrunk copies of their boxes
    configs: [edge_student.yaml]
    overrides: {<<: *hybrid_lr_1e-3, data.init_args.copy_paste: 0.5}
  - name: recipe_lr_5e-4
    configs: [edge_student.yaml]
    overrides: {model.init_args.model: edgenavmamba_student_hybrid, model.init_args.lr: 5.0e-4, data.init_args.copy_paste: 0.0}
  - name: recipe_lr_2e-3
    configs: [edge_student.yaml]
    overrides: {model.init_args.model: edgenavmamba_student_hybrid, model.init_args.lr: 2.0e-3, data.init_args.copy_paste: 0.0}
  # The design card's two ablations, on the edge student at this recipe and budget:
  - name: recipe_no_ssm  # no SSM branch: every block conv-only (one conv branch over all channels)
    configs: [edge_student.yaml]
    overrides: {<<: *hybrid_lr_1e-3, model.init_args.model_kwargs: {use_ssm: false}}
  - name: recipe_unshared  # unshared directions: four S6 cores, one per scan direction (VMamba)
    configs: [edge_student.yaml]
    overrides: {<<: *hybrid_lr_1e-3, model.init_args.model_kwargs: {shared_directions: false}}
  # The spread a row's difference must beat at this budget: recipe_new at two more seeds.
  - name: recipe_new
    configs: [edge_student.yaml]
    overrides: *hybrid_lr_1e-3
    seeds: [1, 2]  # recipe_new_seed1, recipe_new_seed2
