# SAC on NetCapture-v0 (rl-zoo style; override with `netcapture train sac --set key=value`).
algo: sac
env_id: NetCapture-v0
n_envs: 16
workers: 1            # see ppo.yaml
total_timesteps: 100000
residual: false       # true / thrust / trajectory (see ppo.yaml)
residual_speed: 0.05
residual_smc: {}      # see ppo.yaml
checkpoint_every: 20000
env: {}
hyperparams:
  policy: MlpPolicy
  buffer_size: 300000
  learning_starts: 0      # SB3's default warm-up samples uniform actions over the box: 25 N mean
  batch_size: 256         # thrust that snaps the net; its own policy explores gently instead
  learning_rate: 3.0e-4
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  policy_kwargs:
    net_arch: [256, 256]
