# KD at convergence: the teacher trained with the converging recipe, then the edge student
# (edgenavmamba_student_hybrid) distilled from it with the edge student's recipe and budget
# (24 epochs), with both KD terms and with each alone. The no-KD edge student at the same recipe,
# budget and seed is recipes/edge_student_seeds.yaml's seed 0, edge_student (runs/edge_student);
# its seeds give the spread a KD gain must beat. Last, the paper's student distilled the same way,
# the file that ships as edgenavmamba_student. Rows are scored on the held-out test split.
#   edgenav ablate --config recipes/kd.yaml --out benchmarks/results/kd.json --plot ''
#   edgenav ablate --config recipes/kd.yaml --only teacher_converging --out benchmarks/results/kd.json --plot ''
# The teacher runs first (the students read its best checkpoint). Each run resumes from
# runs/NAME/checkpoints/last.ckpt; a run with max_epochs done is skipped.
data: data/shapes
max_epochs: 24
split: test
navigate: false
latency_repeats: 50
runs:
  - name: teacher_converging  # about 8 min an epoch alone on a 2-core AMD EPYC: 12 in about 1.6 h
    configs: [teacher.yaml, recipes/converging.yaml]
    max_epochs: 12
  - name: edge_student_kd
    configs: [student.yaml, recipes/converging.yaml]
    overrides: &distil_edge_student  # the edge student, from the teacher above
      model.init_args.model: edgenavmamba_student_hybrid
      model.init_args.teacher_checkpoint: runs/teacher_converging/checkpoints/best.ckpt
  - name: edge_student_kd_logits  # the KL term alone
    configs: [student.yaml, recipes/converging.yaml]
    overrides: {<<: *distil_edge_student, model.init_args.lambda_feat: 0.0}
  - name: edge_student_kd_features  # the feature term alone
    configs: [student.yaml, recipes/converging.yaml]
    overrides: {<<: *distil_edge_student, model.init_args.lambda_kd: 0.0}
  - name: paper_student_kd  # the paper's student (edgenavmamba_student), distilled at this recipe: what ships as it
    configs: [student.yaml, recipes/converging.yaml]
    overrides: {model.init_args.teacher_checkpoint: runs/teacher_converging/checkpoints/best.ckpt}
