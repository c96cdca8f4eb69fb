# The ablation study: every variant on the same data split and seeds, trained and measured alike.
#   edgenav ablate --config ablations/study.yaml --out benchmarks/results/ablations.json --plot docs/ablations.png
#   edgenav ablate --config ablations/study.yaml --only teacher student student_no_kd --out ... --plot ...
# A run is a name, the configs it starts from and what it changes (overrides, seeds); the runner
# names its loggers and folders runs/NAME itself. Each run resumes from runs/NAME/checkpoints/last.ckpt;
# a run with max_epochs done is skipped. Rows trained "from labels" use the no-KD overlay
# (a DetectorModule); the others distil from the teacher.
data: data/shapes
max_epochs: 2          # the 2-core CPU budget of the published table (the paper's recipe); see recipes/study.yaml
precision: 32-true  # as the other studies; bf16-mixed (float32 scan and losses inside) is faster where the CPU has bf16
latency_repeats: 50
navigation:
  scenario: three_boxes
  episodes: 50
  seed: 100000
runs:
  - name: teacher
    configs: [teacher.yaml]
  - name: student
    configs: [student.yaml]
  - name: student_no_kd
    configs: [student.yaml, ablations/student_no_kd.yaml]
  - name: student_no_feat
    configs: [student.yaml]
    overrides: {model.init_args.lambda_feat: 0.0}
  - name: student_no_logit_kd
    configs: [student.yaml]
    overrides: {model.init_args.lambda_kd: 0.0}
  - name: student_nossm
    configs: [student.yaml, ablations/student_nossm.yaml]
  - name: student_unshared
    configs: [student.yaml, ablations/student_unshared.yaml]
  - name: student_d4  # the fused CPU kernel: the chunked scan at d_state 4 is too slow to train here
    configs: [student.yaml]
    overrides: {model.init_args.model_kwargs: {d_state: 4, scan_backend: fused}}
  - name: student_d16
    configs: [student.yaml]
    overrides: {model.init_args.model_kwargs: {d_state: 16, scan_backend: fused}}
  - name: student_strided
    configs: [student.yaml, ablations/student_no_kd.yaml]
    overrides: {model.init_args.model: edgenavmamba_student_strided}
  - name: student_edge
    configs: [student.yaml, ablations/student_no_kd.yaml]
    overrides: {model.init_args.model: edgenavmamba_student_edge}
  - name: student_strided_elu
    configs: [student.yaml, ablations/student_no_kd.yaml]
    overrides:
      model.init_args.model: edgenavmamba_student_strided
      model.init_args.model_kwargs: {delta_activation: elu_plus_one}
    seeds: [0, 1, 2]
  - name: student_hybrid
    configs: [student.yaml, ablations/student_no_kd.yaml]
    overrides: {model.init_args.model: edgenavmamba_student_hybrid}
    seeds: [0, 1, 2]
  - name: student_half_hybrid  # conv-only in stage 1's first block only
    configs: [student.yaml, ablations/student_no_kd.yaml]
    overrides:
      model.init_args.model: edgenavmamba_student_strided
      model.init_args.model_kwargs: {delta_activation: elu_plus_one, use_ssm: [[false, true], true, true, true]}
  - name: student_hybrid_dense_head
    configs: [student.yaml, ablations/student_no_kd.yaml]
    overrides: {model.init_args.model: edgenavmamba_student_dense_head}
    seeds: [0, 1, 2]
