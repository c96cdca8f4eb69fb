# The recipe study's leads (configs/recipes/study.yaml, 6 epochs) at the shipped budget: the edge
# student (configs/edge_student.yaml) for 24 epochs, as its three seeds at lr 1e-3 in
# edge_student_seeds.yaml were. lr 2e-3 at three seeds, now edge_student.yaml's rate (the edge
# student ships the best of them on val), the no-SSM edge student at that rate, the head whose
# cells may move their anchor point, or that predicts on the stride-4 grid (for the slivers the
# frame cuts), and that head on the no-SSM network (which wins back its cost). Selected on val,
# scored on the held-out test split. The rows pin lr 2e-3 and edgenavmamba_student_hybrid (the
# variant edge_student.yaml named then), so their records hold when the defaults move. The no-SSM
# stride-4 rows train edgenavmamba_student_nossm_stride4's architecture, the edge student since.
#   edgenav ablate --config recipes/leads.yaml --out benchmarks/results/recipe_leads.json --plot ''
#   edgenav ablate --config recipes/leads.yaml --only lead_lr_2e-3 --out ...
# Each run resumes from runs/NAME/checkpoints/last.ckpt; a run with max_epochs done is skipped.
data: data/shapes
max_epochs: 24
split: test
navigate: false
latency_repeats: 50
runs:
  - name: lead_lr_2e-3  # the best 6-epoch row: AdamW at 2e-3 in place of 1e-3
    configs: [edge_student.yaml]
    overrides: &hybrid {model.init_args.model: edgenavmamba_student_hybrid, model.init_args.lr: 2.0e-3, data.init_args.copy_paste: 0.0}
  - name: lead_lr_2e-3  # its spread, and the seed to ship (the best on val)
    configs: [edge_student.yaml]
    overrides: *hybrid
    seeds: [1, 2]  # lead_lr_2e-3_seed1, lead_lr_2e-3_seed2
  - name: lead_no_ssm  # the design card's ablation: no SSM branch, every block conv-only
    configs: [edge_student.yaml]
    overrides: {<<: *hybrid, model.init_args.model_kwargs: {use_ssm: false}}
  - name: lead_no_ssm  # its spread at seeds 1 and 2: does the SSM branch pay at convergence?
    configs: [edge_student.yaml]
    overrides: {<<: *hybrid, model.init_args.model_kwargs: {use_ssm: false}}
    seeds: [1, 2]  # lead_no_ssm_seed1, lead_no_ssm_seed2
  - name: lead_anchor_shift  # each head cell may move its anchor point by up to a cell (DetectionHead)
    configs: [edge_student.yaml]
    overrides: {<<: *hybrid, model.init_args.model_kwargs: {head_anchor_shift: true}}
  - name: lead_head_stride_4  # the head on the stride-4 grid: cell centres 2 px from the frame (DetectionHead)
    configs: [edge_student.yaml]
    overrides: {<<: *hybrid, model.init_args.model_kwargs: {head_stride: 4}}
  - name: lead_no_ssm_head_stride_4  # both: the stride-4 head on the conv-only network
    configs: [edge_student.yaml]
    overrides: {<<: *hybrid, model.init_args.model_kwargs: {use_ssm: false, head_stride: 4}}
  - name: lead_no_ssm_head_stride_4  # its spread at seeds 1 and 2: the best seed-0 lead on val
    configs: [edge_student.yaml]
    overrides: {<<: *hybrid, model.init_args.model_kwargs: {use_ssm: false, head_stride: 4}}
    seeds: [1, 2]  # lead_no_ssm_head_stride_4_seed1, lead_no_ssm_head_stride_4_seed2
  - name: lead_head_stride_4  # its spread at seeds 1 and 2: does the SSM branch pay with the stride-4 head?
    configs: [edge_student.yaml]
    overrides: {<<: *hybrid, model.init_args.model_kwargs: {head_stride: 4}}
    seeds: [1, 2]  # lead_head_stride_4_seed1, lead_head_stride_4_seed2
  # Copy-paste of small boxes (data.init_args.copy_paste: SmallBoxCopyPaste), the issue's other
  # named augmentation: half the training images get 1-3 copies of their own boxes, shrunk to 8-24
  # px, pasted clear of every box, for the far boxes the edge student misses (recall 0.59-0.70 under
  # 16 px). On the edge student's network and recipe; its control is lead_no_ssm_head_stride_4.
  - name: lead_copy_paste
    configs: [edge_student.yaml]
    overrides: &copy_paste
      <<: *hybrid
      model.init_args.model_kwargs: {use_ssm: false, head_stride: 4}
      data.init_args.copy_paste: 0.5
  # Seed 0: test 0.984 / 0.897 (val 0.979 / 0.899); seed 1: test 0.981 / 0.902, val 0.908, the best
  # of all leads on val, and it ships; seed 2: test 0.987 / 0.901; three seeds 0.984+-0.003 / 0.900+-0.002. On the 1,980 fresh scenes of data/shapes_seed7 they score
  # 0.984 / 0.907 and 0.984 / 0.909 against 0.976-0.977 / 0.901-0.904 without copy-paste, so
  # copy_paste: 0.5 is edge_student.yaml's default now (the rows here pin 0 where they had it).
  - name: lead_copy_paste
    configs: [edge_student.yaml]
    overrides: *copy_paste
    seeds: [1, 2]  # lead_copy_paste_seed1, lead_copy_paste_seed2
  # Box sides as distributions (DFL, as in the peer's YOLO11n): the shipped recipe (copy-paste), its
  # head's four distances each a distribution over 16 bins of 8 px (head_box_bins), trained by the
  # distribution focal loss beside GIoU, for the localisation mAP@0.5:0.95 rewards. At seed 1, the
  # shipped seed's, so its val curve compares epoch by epoch.
  - name: lead_dfl
    configs: [edge_student.yaml]
    overrides: &dfl {<<: *copy_paste, model.init_args.model_kwargs: {use_ssm: false, head_stride: 4, head_box_bins: 16}}
    seeds: [1, 2]  # lead_dfl_seed1 (test 0.985 / 0.915, val 0.916), lead_dfl_seed2 (0.984 / 0.914, val 0.915)
  # Seed 0: test 0.986 / 0.920, val 0.918, the best on val, and it ships as edgenavmamba_student_dfl
  # (edge_student.yaml's model since); three seeds 0.985+-0.001 / 0.916+-0.003.
  - name: lead_dfl
    configs: [edge_student.yaml]
    overrides: *dfl
  # The moonshot's budget: a quarter of the peer's 2.58M parameters is 645k, and the DFL student has
  # 738,420, 55% of them in stage 4 (7x7 tokens at 224 px, 2% of the MACs). Stage 4 at 192
  # channels in place of 256: 581,492 params, 0.207 GMACs. Test 0.983 / 0.920 (val 0.982 / 0.921,
  # above lead_dfl's 0.918) in 63.7 fit min: as accurate at 79% of the parameters.
  - name: lead_dfl_narrow
    configs: [edge_student.yaml]
    overrides: &dfl_narrow {<<: *dfl, model.init_args.model_kwargs: {use_ssm: false, head_stride: 4, head_box_bins: 16, dims: [32, 64, 128, 192]}}
  # Task-aligned assignment (TOOD / YOLOv8) with CIoU on the DFL head, the peer's pairing: one change
  # on the shipped DFL row. At the recipe study's 6 epochs it scored +0.003 / +0.003 over centre
  # sampling with GIoU (recipe_task_aligned). Not trained yet.
  - name: lead_dfl_task_aligned
    configs: [edge_student.yaml]
    overrides: {<<: *dfl, model.init_args.assigner: task_aligned, model.init_args.box_loss: ciou}
  # The narrow student at 32 epochs, the most the 90-min student budget holds at the 2.65 min an
  # epoch lead_dfl_narrow took here (63.7 min for 24): does a longer schedule raise the plateau the
  # 24-epoch rows reach from epoch 18 on (val mAP@0.5:0.95 within 0.003 of their last)? Yes:
  # test 0.986 / 0.925 (val 0.983 / 0.926, epoch 28 of 32), the best student on both, in 88.9 fit min.
  - name: lead_dfl_narrow_32_epochs
    configs: [edge_student.yaml]
    max_epochs: 32
    overrides: *dfl_narrow
  - name: lead_dfl_narrow_32_epochs  # its spread at seeds 1 and 2: the moonshot's candidate to ship
    configs: [edge_student.yaml]
    max_epochs: 32
    overrides: *dfl_narrow
    seeds: [1, 2]  # lead_dfl_narrow_32_epochs_seed1, lead_dfl_narrow_32_epochs_seed2
