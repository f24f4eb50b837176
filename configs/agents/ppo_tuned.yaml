# PPO from scratch (action_mode ratio_rate; on the CVPST and with lock-up engine_speed, below), tuned by `cvtgym sweep` on the CVT-TC: study
# tc-ppo-scratch, 10 trials of 3M steps over configs/sweeps/ppo.yaml with ppo_scratch.yaml as the
# base (docs/results/sweep_tc-ppo-scratch/: trial 2 won, validation gap +0.80 % at 2.25M steps
# against +1.2-1.6 % for the hand-tuned recipe). Its parameters, rounded; 3M steps on env v2 (the shipped ppo-cvt-tc).
default:
  n_envs: 256
  total_timesteps: 3000000
  policy: MlpPolicy
  learning_rate: 3.5e-4
  n_steps: 32
  batch_size: 2048
  n_epochs: 4
  gamma: 0.834
  gae_lambda: 0.813
  clip_range: 0.272
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs: {net_arch: [128, 128], activation_fn: tanh, log_std_init: -1.61}
  normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0}
  checkpoint_every: 500000
  eval_every: 500000
  env: {randomize: true, action_mode: ratio_rate}
cvtgym/CVT-TC-v2: {}
# the CVPST commands the engine speed (the env's variator servo turns it into a rate): its step-up
# switch makes one unit of ratio_rate worth 0.13-1.93 /s of overall ratio, and the tuned recipe on
# ratio_rate lands +2.1-2.4 % above the optimum on WLTC against +1.2-1.3 % commanding the engine speed
# (issue 24 item 3, seeds 0 and 1 of each: README "Shipped agents and how they were trained")
cvtgym/CVPST-v2: {env: {action_mode: engine_speed}}
# with the lock-up clutch as a second action, too: WLTC +1.2-1.3 % above the optimum commanding the
# engine speed (seeds 0 and 1) against +1.8-3.9 % on the ratio rate (the v2 agent shipped before, ppo_scratch.yaml, and two seeds of this recipe)
cvtgym/CVT-TC-LockUp-v2: {env: {action_mode: engine_speed}}
