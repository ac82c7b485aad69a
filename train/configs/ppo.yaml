# PPO on NetCapture-v0 (rl-zoo style: one file per algorithm; every key can be overridden with
# `netcapture train ppo --set key=value`, e.g. --set hyperparams.learning_rate=1e-4
# --set env.scenario=paper-a).
algo: ppo
env_id: NetCapture-v0
n_envs: 16            # one batched NetCaptureVectorEnv
workers: 1            # processes the batch is split over (agents.ShardedVecEnv; the same
                      # episodes bit for bit): up to one per free core, e.g. --set workers=4
total_timesteps: 200000
residual: false       # true (thrust): the policy's thrust is added to the SMC's (clipped together at 100 N);
                      # trajectory: its action in [-1, 1] moves the SMC's desired trajectory
residual_speed: 0.05  # trajectory: m/s of desired velocity per unit of action (one number or [x, y, z])
residual_smc: {}      # the SMC a residual acts through: agents.SMCGains fields changed from the defaults
                      # (e.g. --set residual_smc.bag_depth=null); the run's config.yaml records them all
checkpoint_every: 20000   # env steps between checkpoints (all envs together)
env: {}               # NetCapture-v0 keyword arguments (netcapture_env.NetCaptureConfig fields)
hyperparams:
  policy: MlpPolicy
  n_steps: 256        # per env: 16 x 256 = 4096 steps per update (20 s of simulated capture each)
  batch_size: 256
  n_epochs: 10
  learning_rate: 3.0e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs:
    net_arch: [128, 128]
