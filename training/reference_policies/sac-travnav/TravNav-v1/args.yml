algo: sac
env: TravNav-v1
seed: 1
n_timesteps: 300000
conf_file: sac.yml
eval_freq: 25000
eval_episodes: 50
init_from: null
