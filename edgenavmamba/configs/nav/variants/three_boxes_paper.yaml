# Three boxes, the paper's memoryless policy (SB3's 64x64 MLP on this step's 18 values), with the stack8
# variant's workers, batch of 2,048 steps per update and oracle misses: the memory row's baseline.
#   edgenav navigate train --config nav/variants/three_boxes_paper.yaml
base: three_boxes_stack8.yaml
policy:
  net_arch: [64, 64]                   # SB3's default MLP
memory: {kind: none, frames: null}   # this step's 18 values only
ppo:
  batch_size: 128
