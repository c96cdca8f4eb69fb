# Three boxes, a policy with memory: the last 8 states stacked (SB3's VecFrameStack), a 256x256 MLP,
# 8 env workers, and oracle boxes missed the way the edge student misses them (by box size).
#   edgenav navigate train --config nav/variants/three_boxes_stack8.yaml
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
  miss_by_side: [[16, 0.44], [32, 0.06]]  # seed 0 edge student's test recall: 0.56 under 16 px, 0.94 at 16-32
policy:
  net_arch: [256, 256]
memory:
  kind: stack
  frames: 8
ppo:
  learning_rate: 3.0e-4
  batch_size: 256
  n_steps: 256                         # x 8 workers: the paper's 2,048 steps per update
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  ent_coef: 0.01
eval:
  episodes: 50
  every_steps: 50000
  seed: 50000                          # validation seeds pick the best model; reports use 100000 on
