# Observation study: PPO of ppo.yml on TravNav-v1, geodesic progress, control weight 1, coarse patch 7 x 7, NTA penalty 100.
#   trav-env train --algo ppo --env TravNav-v1 --config reward_study/coarse-patch-nta-100.yml --timesteps 2000000 --seed 1 --eval-freq 0
TravNav-v1:
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  n_envs: 16
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  env_kwargs: {progress_metric: geodesic, coarse_patch_size: 7, nta_penalty: 100.0}
  monitor_kwargs: "dict(info_keywords=('is_success',))"
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  ent_coef: 0.0
  policy_kwargs: "dict(net_arch=[128, 128])"
