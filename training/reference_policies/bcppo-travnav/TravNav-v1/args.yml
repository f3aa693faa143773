algo: ppo
env: TravNav-v1
seed: 1
n_timesteps: 1000000
conf_file: ppo.yml
eval_freq: 20000
eval_episodes: 20
init_from: bc:bc-travnav.zip
