n_timesteps: 1000000.0
policy: MlpPolicy
n_envs: 16
normalize: '{''norm_obs'': True, ''norm_reward'': True}'
env_kwargs:
  progress_metric: geodesic
monitor_kwargs: dict(info_keywords=('is_success',))
n_steps: 256
batch_size: 256
n_epochs: 10
learning_rate: 0.0003
gamma: 0.99
gae_lambda: 0.95
ent_coef: 0.0
policy_kwargs: dict(net_arch=[128, 128])
