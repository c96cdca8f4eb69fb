"""Navigation policies: PPO training on the goal-box envs, evaluation episodes, box providers."""
