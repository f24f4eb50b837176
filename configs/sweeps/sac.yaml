# SAC search space for `cvtgym sweep --algo sac` (format: configs/sweeps/ppo.yaml).
# the learning rate: its initial value, and whether it decays linearly to 0 over the run
learning_rate.initial: {type: float, low: 5.0e-5, high: 1.0e-3, log: true}
learning_rate.schedule: {type: categorical, choices: [constant, linear]}
gamma: {type: float, low: 0.8, high: 0.97}
tau: {type: float, low: 0.002, high: 0.02, log: true}
batch_size: {type: categorical, choices: [128, 256, 512]}
gradient_steps: {type: categorical, choices: [1, 2, 4]}
policy_kwargs.net_arch: {type: categorical, choices: [[64, 64], [128, 128], [256, 256]]}
