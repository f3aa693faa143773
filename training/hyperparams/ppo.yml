# PPO on the trav-env environments, in rl-baselines3-zoo's format:
#   trav-env train --algo ppo --env TravNav-v1
#   python -m rl_zoo3.train --algo ppo --env TravNav-v1 --gym-packages trav_env -conf training/hyperparams/ppo.yml
TravNav-v1:
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  n_envs: 16
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  env_kwargs: {progress_metric: geodesic}
  monitor_kwargs: "dict(info_keywords=('is_success',))"
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  ent_coef: 0.0
  policy_kwargs: "dict(net_arch=[128, 128])"

TravTrack-v1:
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  n_envs: 16
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  # references planned ahead: trav-env plan --suite train --episodes 1000 (into the plan cache)
  env_kwargs: {steering_bias: 0.2, episode_pool: 1000}
  monitor_kwargs: "dict(info_keywords=('is_success',))"
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  policy_kwargs: "dict(net_arch=[128, 128])"
