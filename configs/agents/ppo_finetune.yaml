# PPO fine-tuning from a saved policy (cvtgym train --algo ppo --config ppo_finetune --init agent:NAME;
# agents/finetune.py): merged over ppo.yaml like any --config. A small learning rate, a narrow
# exploration, the critic warmed before the actor learns, and an anchor to the init's actions.
default:
  n_envs: 256
  total_timesteps: 1000000
  learning_rate: 3.0e-5
  n_steps: 32
  batch_size: 2048
  n_epochs: 4
  gamma: 0.95
  gae_lambda: 0.9
  clip_range: 0.1
  policy_kwargs: {net_arch: [128, 128], activation_fn: tanh, log_std_init: -2.3}
  normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0}
  critic_warmup_steps: 200000
  anchor_coef: 1.0
  checkpoint_every: 100000
  eval_every: 100000
  env: {randomize: true, action_mode: ratio_rate,
        train_cycles: [ECE, EUDC, ARTEMIS-MOTORWAY-130, synthetic, synthetic-hilly]}
cvtgym/CVT-TC-v2: {}
cvtgym/CVPST-v2: {}
# with the lock-up clutch, ECE drawn four times as often (its 32 km/h cruise at the input-shaft floor,
# where the clone's small negative rates open the clutch): ECE +0.41 % at the best validation against
# +0.61 % with the default mix (README "Distilled and fine-tuned agents")
cvtgym/CVT-TC-LockUp-v2:
  env: {train_cycles: [ECE, ECE, ECE, ECE, EUDC, ARTEMIS-MOTORWAY-130, synthetic, synthetic-hilly]}
