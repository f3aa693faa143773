# Reward study: PPO of ppo.yml on TravNav-v1, geodesic progress, control weight 0.05.
#   trav-env train --algo ppo --env TravNav-v1 --config reward_study/geodesic-control-0.05.yml --timesteps 1000000 --seed 1 --eval-freq 0
TravNav-v1:
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  n_envs: 16
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  env_kwargs: {progress_metric: geodesic, control_cost: 0.05}
  monitor_kwargs: "dict(info_keywords=('is_success',))"
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  ent_coef: 0.0
  policy_kwargs: "dict(net_arch=[128, 128])"
