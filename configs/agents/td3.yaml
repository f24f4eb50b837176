# TD3 hyperparameters keyed by env id (see ppo.yaml for the extra keys).
default:
  n_envs: 8
  total_timesteps: 300000
  policy: MlpPolicy
  learning_rate: 1.0e-3
  buffer_size: 300000
  learning_starts: 2000
  batch_size: 256
  tau: 0.005
  # a ratio decision pays off within seconds: 0.9 as for PPO (SAC on CVT-TC, 200k steps: WLTC 7.30
  # and HWFET 5.90 L/100 km at 0.9 against 7.44 and 6.03 at 0.99)
  gamma: 0.9
  train_freq: 1
  gradient_steps: 1
  # SB3's TD3 explores only by this (none by default): normal noise of sigma 0.1 on actions in [-1, 1]
  action_noise: {type: normal, sigma: 0.1}
  policy_kwargs: {net_arch: [128, 128], activation_fn: relu}
  normalize: {norm_obs: true, norm_reward: false, clip_obs: 10.0}
  checkpoint_every: 50000
  eval_every: 50000
  env: {randomize: true}
# on the CVT-TC: the TD3 sweep's trial 2 (tc-td3-seedaware), commanding the engine speed and scored
# every 12.5k steps (its checkpoints' validation fuel moves by about 0.01 L/100 km from one evaluation
# to the next, so scoring every 37.5k missed the best ones). Seeds 0-5, best validation fuel (L/100 km)
# 6.5433 / 6.5381 / 6.5586 / 6.5280 / 6.5557 / 6.5317 against the economy OOL's 6.5425 (the ratio-rate
# default's best seed 6.576); lower mean gap to the optimum on all 12 report cycles (ECE +2.12
# against +2.18 %, WLTC +1.72 against +2.70 %; README "TD3 on the CVT-TC, commanding the engine speed")
cvtgym/CVT-TC-v2:
  learning_rate: {schedule: linear, initial: 0.00031487308989917515}
  tau: 0.005917631827765696
  gamma: 0.8133363906376867
  action_noise: {type: normal, sigma: 0.26425626654434287}
  policy_kwargs: {net_arch: [256, 256], activation_fn: relu}
  checkpoint_every: 12500
  eval_every: 12500
  env: {action_mode: engine_speed}
cvtgym/CVPST-v2: {}
# with the lock-up clutch TD3 commands the engine speed (the env's variator servo turns it into a
# rate), as PPO does: 3 seeds each, gap to the optimum, mean: ECE +5.2 against +7.0 %, EUDC +2.0
# against +3.6 %, WLTC +3.6 against +4.1 % on the ratio rate; every seed beats the scheduled OOL on
# validation (README "Shipped agents and how they were trained", docs/results/seeds_v2_offpolicy.md)
cvtgym/CVT-TC-LockUp-v2: {env: {action_mode: engine_speed}}
