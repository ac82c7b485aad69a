algo: ppo
env_id: NetCapture-v0
n_envs: 16
workers: 2
total_timesteps: 250000
residual: trajectory
residual_speed:
- 0.005
- 0.005
- 0.05
residual_smc:  # the SMC it was trained on (every agents.SMCGains field): the default, with the twist
  alpha: 1.0
  rho1: 0.05
  rho2: 1.0
  lam: 0.5
  xi: 0.0
  v_traj: 0.04
  traj_duration: null
  decel: 0.02
  actuator_mass: 10.0
  max_thrust: 100.0
  cancel_tether: true
  trajectory: close_and_drag
  close_time: 4.0
  drag_speed: 0.04
  bag_depth: 0.3
  bag_gain: 0.2
  bag_max_speed: 0.2
  bag_min_speed: null
  despin_gain: 0.5
  despin_max_rate: 1.0
  despin_axes: all
  despin_max_tilt: 0.35
  despin_yield: 3000.0
  despin_start: 2.0
  despin_ramp: 1.0
checkpoint_every: 20000
env:
  w_drag: 0
  max_episode_steps: 450  # 22.5 s episodes: the paper's longest run, which evaluate's paper suite runs
hyperparams:
  policy: MlpPolicy
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  learning_rate: 0.0003
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs:
    net_arch:
    - 128
    - 128
    log_std_init: -2.5
  use_sde: true
  sde_sample_freq: -1
seed: 0
run: NetCapture-v0__traj_twist_long__0__1798116882  # the run folder it was trained in (a scratch folder), shipped as train/models/ppo_trajectory
