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
cvtgym/CVT-TC-LockUp-v2: {}
