# PPO on the one_box scenario with the paper's hyperparameters (lr 3e-4, batch 128, n_steps 1024, 500k steps).
#   edgenav navigate train --config nav/one_box.yaml
scenario: one_box
seed: 0
total_timesteps: 500000
n_envs: 2
env:
  image_size: [96, 96]      # the oracle reads boxes from the simulator; the detector runs at 224
  max_episode_steps: 400
oracle:
  noise_std: 0.005          # train for a detector's jitter and misses
  dropout: 0.02
ppo:
  learning_rate: 3.0e-4
  batch_size: 128
  n_steps: 1024
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  ent_coef: 0.01
eval:
  episodes: 50
  every_steps: 25000
  seed: 50000               # validation seeds (model selection); reports use 100000 on (edgenav navigate)
