# The edge student's first converging recipe (configs/edge_student.yaml at lr 1e-3, 24 epochs) at
# three seeds: the spread of its test mAP. The shipped recipe, lr 2e-3, is recipes/leads.yaml's
# lead_lr_2e-3 at three seeds. Seed 0 is runs/edge_student, the
# run `edgenav fit --config configs/edge_student.yaml` makes; seeds 1 and 2 are
# runs/edge_student_seed1 and runs/edge_student_seed2. Each takes about 55 minutes on a 2-core CPU.
#   edgenav ablate --config recipes/edge_student_seeds.yaml --out benchmarks/results/edge_student_seeds.json
#   edgenav ablate --config recipes/edge_student_seeds.yaml --only edge_student_seed1 edge_student_seed2 --out ...
# Each run resumes from runs/NAME/checkpoints/last.ckpt; a run with max_epochs done is skipped.
data: data/shapes
max_epochs: 24
split: test
navigate: false
latency_repeats: 50
runs:
  - name: edge_student
    configs: [edge_student.yaml]
    overrides: {model.init_args.model: edgenavmamba_student_hybrid, model.init_args.lr: 1.0e-3, data.init_args.copy_paste: 0.0}  # edge_student.yaml's variant and rate then
    seeds: [0, 1, 2]
