algo: sac
env: TravNav-v1
seed: 1
n_timesteps: 300000
conf_file: /tmp/sweep2/sac-geo.yml
eval_freq: 0
eval_episodes: 20
init_from: null
