algo: sac
env: TravNav-v1
seed: 1
n_timesteps: 300000
conf_file: /work/main/training/hyperparams/sac.yml
eval_freq: 25000
eval_episodes: 50
init_from: null
