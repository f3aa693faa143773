# TQC (sb3-contrib) with HER on TravNav-v1's goal mode, in rl-baselines3-zoo's format.
#   trav-env train --algo tqc --env TravNav-v1
TravNav-v1:
  n_timesteps: !!float 3e5
  policy: 'MultiInputPolicy'
  n_envs: 4
  env_kwargs: {obs_mode: goal}
  monitor_kwargs: "dict(info_keywords=('is_success',))"
  buffer_size: 300000
  batch_size: 256
  learning_rate: !!float 3e-4
  learning_starts: 5000
  gamma: 0.99
  tau: 0.005
  train_freq: 4
  gradient_steps: 4
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(goal_selection_strategy='future', n_sampled_goal=4, copy_info_dict=True)"
  policy_kwargs: "dict(net_arch=[256, 256], n_critics=2)"
