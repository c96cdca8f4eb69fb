# The ablation study: every variant on the same data split and seeds, trained and measured alike.
#   edgenav ablate --config ablations/study.yaml            # train what is unfinished, then measure
#   edgenav ablate --config ablations/study.yaml --only teacher student student_no_kd
# Each run resumes from runs/NAME/checkpoints/last.ckpt; a run with max_epochs done is skipped.
data: data/shapes
max_epochs: 2          # the 2-core CPU budget of the published table; on a GPU, train for longer
precision: bf16-mixed  # float32 scan and losses inside; use 32-true on hardware without bf16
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
    configs: [student.yaml, ablations/student_no_feat.yaml]
  - name: student_no_logit_kd
    configs: [student.yaml, ablations/student_no_logit_kd.yaml]
  - name: student_nossm
    configs: [student.yaml, ablations/student_nossm.yaml]
  - name: student_unshared
    configs: [student.yaml, ablations/student_unshared.yaml]
  - name: student_d4
    configs: [student.yaml, ablations/student_d4.yaml]
  - name: student_d16
    configs: [student.yaml, ablations/student_d16.yaml]
  - name: student_strided
    configs: [student.yaml, ablations/student_strided.yaml]
  - name: student_edge
    configs: [student.yaml, ablations/student_edge.yaml]
  - name: student_strided_elu
    configs: [student.yaml, ablations/student_strided_elu.yaml]
  - name: student_hybrid
    configs: [student.yaml, ablations/student_hybrid.yaml]
  - name: student_half_hybrid
    configs: [student.yaml, ablations/student_half_hybrid.yaml]
  - name: student_strided_elu_seed1
    configs: [student.yaml, ablations/student_strided_elu_seed1.yaml]
  - name: student_hybrid_seed1
    configs: [student.yaml, ablations/student_hybrid_seed1.yaml]
  - name: student_strided_elu_seed2
    configs: [student.yaml, ablations/student_strided_elu_seed2.yaml]
  - name: student_hybrid_seed2
    configs: [student.yaml, ablations/student_hybrid_seed2.yaml]
  - name: student_hybrid_dense_head
    configs: [student.yaml, ablations/student_hybrid_dense_head.yaml]
  - name: student_hybrid_dense_head_seed1
    configs: [student.yaml, ablations/student_hybrid_dense_head_seed1.yaml]
  - name: student_hybrid_dense_head_seed2
    configs: [student.yaml, ablations/student_hybrid_dense_head_seed2.yaml]
