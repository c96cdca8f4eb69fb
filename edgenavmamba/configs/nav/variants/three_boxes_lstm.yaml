# Three boxes, a policy with recurrent memory: sb3-contrib's RecurrentPPO, a 64-unit LSTM before a
# 64x64 MLP and the paper's minibatch of 128; otherwise the stack8 variant. It trains and evaluates
# in Python only (no ONNX export).
#   edgenav navigate train --config nav/variants/three_boxes_lstm.yaml
scenario: three_boxes
seed: 0
total_timesteps: 500000
n_envs: 8
env:
  image_size: [96, 96]
  max_episode_steps: 400
oracle:
  noise_std: 0.005
  dropout: 0.02                        # boxes of 32 px and more (the student's recall there: 0.98)
  miss_by_side: [[16, 0.44], [32, 0.06]]  # the edge student's test recall: 0.56 under 16 px, 0.94 at 16-32
policy:
  net_arch: [64, 64]
memory:
  kind: lstm
  hidden: 64
ppo:
  learning_rate: 3.0e-4
  batch_size: 128
  n_steps: 256                         # x 8 workers: the paper's 2,048 steps per update
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  ent_coef: 0.01
eval:
  episodes: 50
  every_steps: 50000
  seed: 50000                          # validation seeds pick the best model; reports use 100000 on
