# PPO search space for `cvtgym sweep --algo ppo` (trials start from configs/agents/ppo.yaml, or
# --config merged over it). Each key is an agent config key, or MAPPING.KEY for one entry of
# policy_kwargs / normalize / env:
#   KEY: {type: float, low: L, high: H, log: true|false}
#   KEY: {type: int, low: L, high: H, step: S, log: true|false}
#   KEY: {type: categorical, choices: [...]}      (lists and mappings allowed as choices)
# Ranges are around the hand-tuned values (configs/agents/ppo_scratch.yaml): a ratio decision pays
# off within seconds, so short horizons (gamma 0.8-0.97) are the interesting region.
# the learning rate: its initial value, and whether it decays linearly to 0 over the run
learning_rate.initial: {type: float, low: 5.0e-5, high: 1.0e-3, log: true}
learning_rate.schedule: {type: categorical, choices: [constant, linear]}
gamma: {type: float, low: 0.8, high: 0.97}
gae_lambda: {type: float, low: 0.8, high: 0.98}
n_epochs: {type: int, low: 3, high: 10}
clip_range: {type: float, low: 0.1, high: 0.3}
policy_kwargs.net_arch: {type: categorical, choices: [[64, 64], [128, 128], [256, 256]]}
policy_kwargs.log_std_init: {type: float, low: -3.0, high: -1.0}
