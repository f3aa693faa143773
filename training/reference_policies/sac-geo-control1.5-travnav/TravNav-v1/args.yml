algo: sac
env: TravNav-v1
seed: 2
n_timesteps: 600000
conf_file: reward_study/sac-geodesic-control-1.5.yml
eval_freq: 0
eval_episodes: 20
init_from: null
