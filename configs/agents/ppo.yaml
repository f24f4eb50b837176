# PPO hyperparameters keyed by env id (data only: activations and schedules by name).
# Keys: SB3 PPO arguments, plus n_envs, total_timesteps, normalize, env (env config overrides),
# checkpoint_every, eval_every (env steps), validation_cycles.
default:
  n_envs: 64
  total_timesteps: 2000000
  policy: MlpPolicy
  learning_rate: {schedule: linear, initial: 3.0e-4}
  n_steps: 64
  batch_size: 1024
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs: {net_arch: [64, 64], activation_fn: tanh, log_std_init: -1.0}
  normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0}
  checkpoint_every: 100000
  eval_every: 100000
  validation_cycles: [NEDC, WLTC]
  env: {randomize: true, action_mode: engine_speed}
cvtgym/CVT-TC-v0: {}
cvtgym/CVPST-v0: {}
