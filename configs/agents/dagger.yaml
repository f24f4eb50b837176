# Distillation from a teacher (cvtgym distill; agents/distill.py documents every key). Keyed by env
# id like the other agent configs: default, then each id's entry merged over it.
default:
  teacher: baseline:mpc@5          # the MPC over the agent's 5 s preview (plans from the env's exact state)
  rounds: 5                        # round 0: the teacher drives; then the student drives, the teacher labels
  episodes:                        # per round: cycle -> episodes (the first of a named cycle: the nominal car)
    ECE: 3
    EUDC: 2
    ARTEMIS-MOTORWAY-130: 1
    synthetic: 12
    synthetic-hilly: 6
  randomize: true                  # the other episodes drive a car randomised as the env's randomization says
  policy_kwargs: {net_arch: [128, 128], activation_fn: tanh, log_std_init: -1.61}   # the shipped PPO's actor
  fit: {loss: l1, epochs: 30, batch_size: 256, learning_rate: 1.0e-3}
  env: {action_mode: ratio_rate}   # the MPC's levels are ratio rates
  workers: 2
cvtgym/CVT-TC-v2: {}
cvtgym/CVPST-v2: {}
cvtgym/CVT-TC-LockUp-v2: {}
