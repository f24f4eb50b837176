# SAC hyperparameters keyed by env id (see ppo.yaml for the extra keys).
# The recipe is trial 4 of the seed-aware sweep `tc-sac-seedaware` on the CVT-TC (2 seeds, scored by
# the worse one: +1.47 % against +1.8 % for the previous recipe, docs/results/sweep_tc-sac-seedaware):
# a learning rate decaying linearly from 2.7e-4, gamma 0.835, a faster target (tau 0.016), 2 gradient
# steps per env step on batches of 128, a [64, 64] network and 150k env steps. Against the previous
# recipe (lr 3e-4 constant, gamma 0.9, tau 0.005, batch 256, 1 step, [128, 128], 300k), 3 seeds each,
# best mean validation fuel (WLTC, HWFET; L/100 km): CVT-TC 6.534 / 6.551 / 6.560 against 6.560 /
# 6.560 / 6.597 (the economy OOL: 6.543), CVPST 6.122 / 6.138 / 6.141 against 6.149 / 6.151 / 6.184
# (README "Shipped agents and how they were trained", docs/results/seeds_v2_sac.md).
default:
  n_envs: 8
  total_timesteps: 150000
  policy: MlpPolicy
  learning_rate: {schedule: linear, initial: 0.00026748367719624065}
  buffer_size: 300000
  learning_starts: 2000
  batch_size: 128
  tau: 0.015669519856347288
  # a ratio decision pays off within seconds (the sweep's 0.835; 0.9 measured better than 0.99:
  # SAC on CVT-TC, 200k steps, WLTC 7.30 and HWFET 5.90 L/100 km at 0.9 against 7.44 and 6.03)
  gamma: 0.8347548390795
  train_freq: 1
  gradient_steps: 2
  policy_kwargs: {net_arch: [64, 64], activation_fn: relu}
  normalize: {norm_obs: true, norm_reward: false, clip_obs: 10.0}
  checkpoint_every: 37500
  eval_every: 37500
  env: {randomize: true}
cvtgym/CVT-TC-v2: {}
cvtgym/CVPST-v2: {}
# with the lock-up clutch SAC commands the engine speed (the env's variator servo turns it into a
# rate), as PPO and TD3 do, for 300k env steps (3 seeds: best checkpoints at 262k-300k, validation
# 5.761 / 5.775 / 5.791 against the scheduled OOL's 5.832; the previous recipe on the engine speed
# 5.837-5.881, on the ratio rate 5.801-5.867)
cvtgym/CVT-TC-LockUp-v2: {total_timesteps: 300000, env: {action_mode: engine_speed}}
