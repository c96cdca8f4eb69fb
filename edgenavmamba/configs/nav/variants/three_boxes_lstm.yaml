# Three boxes, a policy with recurrent memory: sb3-contrib's RecurrentPPO, a 64-unit LSTM before a
# 64x64 MLP and the paper's minibatch of 128; otherwise the stack8 variant. It trains and evaluates
# in Python only (no ONNX export).
#   edgenav navigate train --config nav/variants/three_boxes_lstm.yaml
base: three_boxes_stack8.yaml
policy:
  net_arch: [64, 64]
memory:
  kind: lstm
  hidden: 64
  frames: null
ppo:
  batch_size: 128
