# PPO hyperparameters for the swq-gym ids, in RL Zoo's format (rl_zoo3 --conf-file).
# Tuned briefly with Optuna by scripts/tune_hyperparams.py (docs/hyperparams.md);
# `swq-gym train --algo ppo|maskable-ppo` takes them as its defaults.

SwqDoS-Strategy1-v0:
  n_envs: 4
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 512
  batch_size: 256
  gamma: 0.95
  n_epochs: 4
  ent_coef: 0.00140923
  learning_rate: !!float 0.000686972

SwqDoS-Strategy1Cor-v0:
  n_envs: 4
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 512
  batch_size: 256
  gamma: 0.95
  n_epochs: 4
  ent_coef: 0.00140923
  learning_rate: !!float 0.000686972

SwqDoS-Strategy2-v0:
  n_envs: 4
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 512
  batch_size: 256
  gamma: 0.95
  n_epochs: 4
  ent_coef: 0.00140923
  learning_rate: !!float 0.000686972

SwqDoS-Strategy3-v0:
  n_envs: 4
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 512
  batch_size: 256
  gamma: 0.95
  n_epochs: 4
  ent_coef: 0.00140923
  learning_rate: !!float 0.000686972

SwqDoS-Strategy4TT-v0:
  n_envs: 4
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 512
  batch_size: 256
  gamma: 0.95
  n_epochs: 4
  ent_coef: 0.00140923
  learning_rate: !!float 0.000686972

SwqDoS-Strategy4ET-v0:
  n_envs: 4
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 512
  batch_size: 256
  gamma: 0.95
  n_epochs: 4
  ent_coef: 0.00140923
  learning_rate: !!float 0.000686972

SwqDoSDefender-Strategy1-v0:
  n_envs: 4
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 512
  batch_size: 256
  gamma: 0.95
  n_epochs: 4
  ent_coef: 0.00140923
  learning_rate: !!float 0.000686972

SwqDoSDefender-Strategy1Cor-v0:
  n_envs: 4
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 512
  batch_size: 256
  gamma: 0.95
  n_epochs: 4
  ent_coef: 0.00140923
  learning_rate: !!float 0.000686972

SwqDoSDefender-Strategy2-v0:
  n_envs: 4
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 512
  batch_size: 256
  gamma: 0.95
  n_epochs: 4
  ent_coef: 0.00140923
  learning_rate: !!float 0.000686972

SwqDoSDefender-Strategy3-v0:
  n_envs: 4
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 512
  batch_size: 256
  gamma: 0.95
  n_epochs: 4
  ent_coef: 0.00140923
  learning_rate: !!float 0.000686972

SwqDoSDefender-Strategy4TT-v0:
  n_envs: 4
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 512
  batch_size: 256
  gamma: 0.95
  n_epochs: 4
  ent_coef: 0.00140923
  learning_rate: !!float 0.000686972

SwqDoSDefender-Strategy4ET-v0:
  n_envs: 4
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 512
  batch_size: 256
  gamma: 0.95
  n_epochs: 4
  ent_coef: 0.00140923
  learning_rate: !!float 0.000686972
