# KD at convergence: a teacher trained with the edge student's recipe and budget
# (configs/edge_student.yaml: AdamW 2e-3, 24 epochs), then the edge student of the time
# (edgenavmamba_student_hybrid) distilled from it with that same recipe and budget, with both KD
# terms and with each alone. The no-KD edge student at the same recipe, budget and seed is
# recipes/leads.yaml's lead_lr_2e-3 (seed 0); its three seeds give the spread a KD gain must
# beat. Next, the paper's student from labels and distilled the same way: the better of the two
# on val ships as edgenavmamba_student. Then the teacher on the stride-4 grid of the edge student
# shipped since (edgenavmamba_student_nossm_stride4), and that student distilled from it; its
# no-KD seeds are recipes/leads.yaml's lead_no_ssm_head_stride_4. Rows are scored on the
# held-out test split.
# The students distil from a shipped teacher file (teacher_edge_recipe's or teacher_head_stride_4's
# best checkpoint, stored as float16 with the same val mAP), so they need no teacher run here:
#   edgenav ablate --config recipes/kd.yaml --out benchmarks/results/kd.json --plot '' \
#     --only edge_student_kd edge_student_kd_logits edge_student_kd_features paper_student_no_kd paper_student_kd \
#            edge_student_stride4_kd edge_student_stride4_kd_10_epochs edge_student_stride4_kd_logits \
#            edge_student_stride4_kd_features edge_student_stride4_no_kd_10_epochs \
#            edge_student_stride4_late_kl edge_student_stride4_late_kl_control
# The whole study, in file order (its three teachers take about 8.5 h here):
#   edgenav ablate --config recipes/kd.yaml --out benchmarks/results/kd.json --plot ''
# Each run resumes from runs/NAME/checkpoints/last.ckpt; a run with max_epochs done is skipped.
data: data/shapes
max_epochs: 24
split: test
navigate: false
latency_repeats: 50
runs:
  # The converging overlay's lr 1e-3 for 12 epochs: about 7 min an epoch alone on a 2-core AMD
  # EPYC. It stops short of the edge student (val mAP@0.5:0.95 0.86 against 0.89), so the teacher
  # below trains with the student's whole recipe.
  - name: teacher_converging
    configs: [teacher.yaml, recipes/converging.yaml]
    max_epochs: 12
  # lr 2e-3, 24 epochs: 189 min here, test 0.980 / 0.905; it ships as edgenavmamba_teacher. A KD
  # epoch of the edge student takes about 6 min on a 2-core AMD EPYC, 2.1x a no-KD one: the
  # teacher's forward pass costs more than the student's whole training step.
  - name: teacher_edge_recipe
    configs: [teacher.yaml, recipes/converging.yaml]
    overrides: {model.init_args.lr: 2.0e-3}
  - name: edge_student_kd
    configs: [student.yaml, recipes/converging.yaml]
    overrides: &distil_edge_student  # the edge student at its recipe, from the shipped teacher
      model.init_args.model: edgenavmamba_student_hybrid
      model.init_args.lr: 2.0e-3
      model.init_args.teacher_checkpoint: edgenavmamba/weights/edgenavmamba_teacher.ckpt
  - name: edge_student_kd_logits  # the KL term alone
    configs: [student.yaml, recipes/converging.yaml]
    overrides: {<<: *distil_edge_student, model.init_args.lambda_feat: 0.0}
  - name: edge_student_kd_features  # the feature term alone
    configs: [student.yaml, recipes/converging.yaml]
    overrides: {<<: *distil_edge_student, model.init_args.lambda_kd: 0.0}
  # The paper's student (edgenavmamba_student) from labels alone at the edge student's recipe and
  # budget, and then distilled the same way. The better of the two on val ships as it.
  - name: paper_student_no_kd
    configs: [edge_student.yaml]
    overrides: {model.init_args.model: edgenavmamba_student, model.init_args.lr: 2.0e-3, data.init_args.copy_paste: 0.0}
  - name: paper_student_kd
    configs: [student.yaml, recipes/converging.yaml]
    overrides:
      model.init_args.lr: 2.0e-3
      model.init_args.teacher_checkpoint: edgenavmamba/weights/edgenavmamba_teacher.ckpt
  # The teacher with the edge student's stride-4 head (2,493,928 params), at the shipped teacher's
  # recipe: is it at least as accurate as the edge student on both metrics? About 4 h here; it
  # resumes across sessions to the same result (EpochSeededSampler). Its best checkpoint ships
  # with benchmarks/ship_weights.py --teacher-stride4, as edgenavmamba_teacher_stride4.
  - name: teacher_head_stride_4
    configs: [teacher.yaml, recipes/converging.yaml]
    overrides: {model.init_args.lr: 2.0e-3, model.init_args.model_kwargs: {head_stride: 4}}
  # The edge student (edgenavmamba_student_nossm_stride4) distilled from the teacher on its grid
  # (teacher_head_stride_4's best, as shipped), both KD terms, at the edge recipe and budget. Its
  # no-KD counterparts are recipes/leads.yaml's three lead_no_ssm_head_stride_4 seeds. A KD epoch
  # costs about twice a no-KD one (the teacher's forward pass), so it takes about 2.7 h here.
  - name: edge_student_stride4_kd
    configs: [student.yaml, recipes/converging.yaml]
    overrides: &distil_edge_student_stride4
      model.init_args.model: edgenavmamba_student_nossm_stride4
      model.init_args.lr: 2.0e-3
      model.init_args.teacher_checkpoint: edgenavmamba/weights/edgenavmamba_teacher_stride4.ckpt
  # Seed 0 above: test 0.984 / 0.894 against 0.979 / 0.895 without KD, in 172 min. Its val mAP@0.5
  # had reached 0.978 by epoch 8, so the rows below train 10 epochs, which fit the 90-min student
  # budget: both terms, each term alone, and no KD at the same 10 epochs (does KD pay within the
  # budget, and which term?). Both terms: test 0.972 / 0.849 in 70 min, against 0.977 / 0.862 in
  # 27 min without KD, so no further seeds of it are trained.
  - name: edge_student_stride4_kd_10_epochs
    configs: [student.yaml, recipes/converging.yaml]
    max_epochs: 10
    overrides: *distil_edge_student_stride4
  - name: edge_student_stride4_kd_logits  # the KL term alone
    configs: [student.yaml, recipes/converging.yaml]
    max_epochs: 10
    overrides: {<<: *distil_edge_student_stride4, model.init_args.lambda_feat: 0.0}
  # The feature term alone: test 0.978 / 0.866 in 88 min, level with no KD; the KL term alone
  # scores as both terms do (0.970 / 0.847), so neither term pays within the budget.
  - name: edge_student_stride4_kd_features  # the feature term alone
    configs: [student.yaml, recipes/converging.yaml]
    max_epochs: 10
    overrides: {<<: *distil_edge_student_stride4, model.init_args.lambda_kd: 0.0}
  - name: edge_student_stride4_no_kd_10_epochs  # the edge student's own config then, from labels alone
    configs: [edge_student.yaml]
    max_epochs: 10
    overrides: {model.init_args.model: edgenavmamba_student_nossm_stride4, data.init_args.copy_paste: 0.0}
  # The KL term for the last 4 of the 24 epochs only (kd_start_epoch 20). In the 10-epoch rows KD
  # slowed the start (val mAP@0.5 0.70 against 0.89 after one epoch, the KL term alone as much as
  # both), and a KD epoch costs 2.6x a no-KD one; so the student learns from labels, then the
  # teacher's class scores refine it. The feature term stays off: its adapters would start from
  # scratch on a trained student (the term starts near 11, against the KL term's 0.05 late on).
  # Seed 0: test 0.980 / 0.897 in 116 fit min (20 labels epochs took 78 on a slower host than the
  # 10-epoch rows', the 4 KD epochs 38), the same as its control below (0.980 / 0.897, 93 min).
  - name: edge_student_stride4_late_kl
    configs: [student.yaml, recipes/converging.yaml]
    overrides:
      <<: *distil_edge_student_stride4
      model.init_args.lambda_feat: 0.0
      model.init_args.kd_start_epoch: 20
    seeds: [0]  # seed 0 only: it scored level with its control below, so seeds 1 and 2 are not trained
  # Its control: the same run with the KL term never switched on (kd_start_epoch 24, so all 24
  # epochs learn from labels and the teacher is never run). Up to epoch 20 it is late_kl's module,
  # seed and data, so the two differ in the KL term of the last 4 epochs. Here it resumed from
  # late_kl's epoch-19 last.ckpt, copied into runs/edge_student_stride4_late_kl_control/checkpoints/
  # (its folder paths rewritten), so the pair shares those 20 epochs' weights exactly; from scratch
  # it trains all 24.
  - name: edge_student_stride4_late_kl_control
    configs: [student.yaml, recipes/converging.yaml]
    overrides:
      <<: *distil_edge_student_stride4
      model.init_args.lambda_feat: 0.0
      model.init_args.kd_start_epoch: 24
    seeds: [0]  # late_kl's seed, named in full
  # The stride-4 teacher with the DFL head and copy-paste of the edge student that may ship next
  # (recipes/leads.yaml's lead_dfl: test 0.985 / 0.915 at seed 1, above teacher_head_stride_4's
  # 0.985 / 0.912), so the teacher stays at least as accurate as the student it teaches. 20 epochs
  # in place of 24, for the 4 h teacher budget: teacher_head_stride_4 took about 10 min an epoch
  # here. It resumes across sessions to the same result (EpochSeededSampler). Test 0.989 / 0.927
  # (val 0.986 / 0.934 at epoch 16 of 20; 158 fit min); it ships as edgenavmamba_teacher_dfl.
  - name: teacher_dfl
    configs: [teacher.yaml, recipes/converging.yaml]
    max_epochs: 20
    overrides:
      model.init_args.lr: 2.0e-3
      model.init_args.model_kwargs: {head_stride: 4, head_box_bins: 16}
      data.init_args.copy_paste: 0.5
  # Localisation distillation (LD, Zheng et al. 2022) into the narrow DFL student
  # (edgenavmamba_student_dfl_narrow, the moonshot's parameter budget): the box-side term alone,
  # KL of each side's 16 bins at T 10 against the DFL teacher's (val mAP@0.5:0.95 0.934 against
  # the student's 0.921), weighted as the DFL term. The teacher runs in the last 6 epochs only
  # (kd_start_epoch 18, as late_kl), which fits the 90-min student budget: about 48 minutes from
  # labels, then about 6.4 an epoch (late_kl's 2.4x a labels epoch), 86 in all. Its control is
  # recipes/leads.yaml's lead_dfl_narrow (seed 0, the same recipe and epochs from labels alone).
  # Not trained yet.
  - name: edge_student_narrow_late_ld
    configs: [student.yaml, recipes/converging.yaml]
    overrides:
      model.init_args.model: edgenavmamba_student_dfl_narrow
      model.init_args.lr: 2.0e-3
      model.init_args.teacher_checkpoint: edgenavmamba/weights/edgenavmamba_teacher_dfl.ckpt
      model.init_args.lambda_kd: 0.0
      model.init_args.lambda_feat: 0.0
      model.init_args.lambda_box: 1.0
      model.init_args.kd_start_epoch: 18
      data.init_args.copy_paste: 0.5
