# SAC on TravNav-v1 trained on Perlin and real (DEM) terrains, drawn half and half: the
# best Perlin config (reward_study/sac-geodesic-control-1.5.yml) with
# terrain_seeds "train+dem-train"; selected on "val+dem-val". In rl-baselines3-zoo's format:
#   trav-env train --algo sac --env TravNav-v1 --config terrain_study/sac-geodesic-control-1.5-dem-mix.yml --seed 1 --timesteps 300000 --eval-freq 25000 --eval-episodes 100
TravNav-v1:
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  n_envs: 4
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  env_kwargs: {progress_metric: geodesic, geodesic_observation: true, control_cost: 1.5, terrain_seeds: "train+dem-train"}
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
