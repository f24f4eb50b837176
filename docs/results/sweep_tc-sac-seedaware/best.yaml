# best trial 4 of study 'tc-sac-seedaware': validation gap +1.47 % to the optimum
# parameters: {"learning_rate.initial": 0.00026748367719624065, "learning_rate.schedule": "\"linear\"", "gamma": 0.8347548390795, "tau": 0.015669519856347288, "batch_size": "128", "gradient_steps": "2", "policy_kwargs.net_arch": "[64, 64]"}
default:
  n_envs: 8
  total_timesteps: 150000
  policy: MlpPolicy
  learning_rate:
    schedule: linear
    initial: 0.00026748367719624065
  buffer_size: 300000
  learning_starts: 2000
  batch_size: 128
  tau: 0.015669519856347288
  gamma: 0.8347548390795
  train_freq: 1
  gradient_steps: 2
  policy_kwargs:
    net_arch:
    - 64
    - 64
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
