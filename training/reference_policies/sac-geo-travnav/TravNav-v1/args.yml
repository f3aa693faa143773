algo: sac
env: TravNav-v1
seed: 1
n_timesteps: 600000
conf_file: reward_study/sac-geodesic-observation.yml
eval_freq: 0
eval_episodes: 20
init_from: null
