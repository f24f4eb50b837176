# PPO hyperparameters keyed by env id (data only: activations and schedules by name): the residual
# agents (ool_residual). configs/agents/ppo_scratch.yaml: the same PPO from scratch on the ratio rate.
# Keys: SB3 PPO arguments, plus n_envs, total_timesteps, normalize, env (env config overrides),
# checkpoint_every, eval_every (env steps), validation_cycles (default: the env config's).
# The shipped CVPST agent (agents/pretrained/ppo-cvpst) was trained with exactly this file (env v2, 3M steps).
default:
  n_envs: 256
  total_timesteps: 3000000
  policy: MlpPolicy
  learning_rate: {schedule: linear, initial: 3.0e-4}
  n_steps: 32
  batch_size: 2048
  n_epochs: 5
  # a ratio decision pays off within seconds (fuel now, engine inertia); a 10 s horizon keeps
  # the advantage estimates far less noisy than 0.99 (measured: NEDC/WLTC fuel after 1M steps)
  gamma: 0.9
  gae_lambda: 0.9
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs: {net_arch: [64, 64], activation_fn: tanh, log_std_init: -2.0}
  normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0}
  checkpoint_every: 500000
  eval_every: 500000
  # residual on the economy OOL's speed target (envs/cvt_env.py, action_mode); domain randomisation on
  env: {randomize: true, action_mode: ool_residual}
cvtgym/CVT-TC-v2: {}
cvtgym/CVPST-v2: {}
cvtgym/CVT-TC-LockUp-v2: {}
