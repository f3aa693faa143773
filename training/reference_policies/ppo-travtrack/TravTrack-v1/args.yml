algo: ppo
env: TravTrack-v1
seed: 1
n_timesteps: 1000000
conf_file: /work/main/training/hyperparams/ppo.yml
eval_freq: 20000
eval_episodes: 20
init_from: null
