# RLlib PPO (Ray's new API stack) for `cvtgym train --engine rllib`, keyed by env id (data only).
# Keys: PPOConfig.training arguments (gamma, lambda_, lr, clip_param, train_batch_size_per_learner,
# minibatch_size, num_epochs, entropy_coeff, vf_loss_coeff, grad_clip), the default RLModule's
# fcnet_hiddens and fcnet_activation, num_envs_per_env_runner (cars per EnvRunner, one compiled
# batch: the id's native vector env), total_timesteps and env (env config overrides).
# The same discount as the SB3 recipes: a ratio decision pays off within seconds.
default:
  total_timesteps: 1000000
  num_envs_per_env_runner: 16
  gamma: 0.9
  lambda_: 0.9
  lr: 3.0e-4
  clip_param: 0.2
  train_batch_size_per_learner: 4096
  minibatch_size: 512
  num_epochs: 5
  entropy_coeff: 0.0
  vf_loss_coeff: 0.5
  grad_clip: 0.5
  fcnet_hiddens: [64, 64]
  fcnet_activation: tanh
  env: {}
cvtgym/CVT-TC-v2: {}
cvtgym/CVPST-v2: {}
cvtgym/CVT-TC-LockUp-v2: {}
