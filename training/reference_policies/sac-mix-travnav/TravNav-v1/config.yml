n_timesteps: 300000.0
policy: MlpPolicy
n_envs: 4
normalize: '{''norm_obs'': True, ''norm_reward'': False}'
env_kwargs:
  progress_metric: geodesic
  geodesic_observation: true
  control_cost: 1.5
  terrain_seeds: train+dem-train
monitor_kwargs: dict(info_keywords=('is_success',))
buffer_size: 300000
batch_size: 256
learning_rate: 0.0003
learning_starts: 5000
gamma: 0.99
tau: 0.005
train_freq: 4
gradient_steps: 4
policy_kwargs: dict(net_arch=[256, 256])
