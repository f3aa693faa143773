algo: ppo
env: TravNav-v1
seed: 1
n_timesteps: 1000000
conf_file: /work/main/training/hyperparams/ppo.yml
eval_freq: 100000
eval_episodes: 50
init_from: bc:/tmp/runs/bc/TravNav-v1.zip
