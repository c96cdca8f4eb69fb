# Three boxes, the paper's memoryless state (this step's 18 values) with the stack8 variant's
# 256x256 MLP: whether a bigger network alone does what memory does. Otherwise the stack8 variant.
#   edgenav navigate train --config nav/variants/three_boxes_mlp256.yaml --out runs/nav/three_boxes_mlp256
base: three_boxes_stack8.yaml
memory: {kind: none, frames: null}   # this step's 18 values only
