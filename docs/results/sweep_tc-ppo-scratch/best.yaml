# best trial 2 of study 'tc-ppo-scratch': validation gap +0.80 % to the optimum
# parameters: {"learning_rate": 0.00035320585713009253, "gamma": 0.8343526233385861, "gae_lambda": 0.8128202380593771, "n_epochs": 4, "clip_range": 0.2722905940113469, "policy_kwargs.net_arch": "[128, 128]", "policy_kwargs.log_std_init": -1.6108466721817518}
default:
  n_envs: 256
  total_timesteps: 3000000
  policy: MlpPolicy
  learning_rate: 0.00035320585713009253
  n_steps: 32
  batch_size: 2048
  n_epochs: 4
  gamma: 0.8343526233385861
  gae_lambda: 0.8128202380593771
  clip_range: 0.2722905940113469
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs:
    net_arch:
    - 128
    - 128
    activation_fn: tanh
    log_std_init: -1.6108466721817518
  normalize:
    norm_obs: true
    norm_reward: true
    clip_obs: 10.0
  checkpoint_every: 750000
  eval_every: 750000
  env:
    randomize: true
    action_mode: ratio_rate
cvtgym/CVT-TC-v1: {}
