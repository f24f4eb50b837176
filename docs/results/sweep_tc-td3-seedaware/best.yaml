# best trial 2 of study 'tc-td3-seedaware': validation gap +2.32 % to the optimum
# parameters: {"learning_rate.initial": 0.00031487308989917515, "learning_rate.schedule": "\"linear\"", "gamma": 0.8133363906376867, "tau": 0.005917631827765696, "batch_size": "256", "action_noise.sigma": 0.26425626654434287, "policy_kwargs.net_arch": "[256, 256]"}
default:
  n_envs: 8
  total_timesteps: 150000
  policy: MlpPolicy
  learning_rate:
    schedule: linear
    initial: 0.00031487308989917515
  buffer_size: 300000
  learning_starts: 2000
  batch_size: 256
  tau: 0.005917631827765696
  gamma: 0.8133363906376867
  train_freq: 1
  gradient_steps: 1
  action_noise:
    type: normal
    sigma: 0.26425626654434287
  policy_kwargs:
    net_arch:
    - 256
    - 256
    activation_fn: relu
  normalize:
    norm_obs: true
    norm_reward: false
    clip_obs: 10.0
  checkpoint_every: 37500
  eval_every: 37500
  env:
    randomize: true
cvtgym/CVT-TC-v2: {}
