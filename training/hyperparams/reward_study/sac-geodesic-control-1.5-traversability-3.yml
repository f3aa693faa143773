# SAC on TravNav-v1 with the geodesic observation and the control cost weighted 1.5 and the traversability cost 3, in rl-baselines3-zoo's format:
#   trav-env train --algo sac --env TravNav-v1 --config reward_study/sac-geodesic-control-1.5-traversability-3.yml --seed 1 --timesteps 600000 --eval-freq 0 --checkpoint-freq 0
TravNav-v1:
  n_timesteps: !!float 6e5
  policy: 'MlpPolicy'
  n_envs: 4
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  env_kwargs: {progress_metric: geodesic, geodesic_observation: true, control_cost: 1.5, traversability_cost: 3.0}
  monitor_kwargs: "dict(info_keywords=('is_success',))"
  buffer_size: 300000
  batch_size: 256
  learning_rate: !!float 3e-4
  learning_starts: 5000
  gamma: 0.99
  tau: 0.005
  train_freq: 4
  gradient_steps: 4
  policy_kwargs: "dict(net_arch=[256, 256])"
