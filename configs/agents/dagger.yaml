# Distillation from a teacher (cvtgym distill; agents/distill.py documents every key). Keyed by env
# id like the other agent configs: default, then each id's entry merged over it (`episodes` replaces
# as a whole). The recipe of the shipped distilled agents (README "Distilled agents"): the MPC over the
# agent's 5 s preview on a finer grid than the board's (17 levels: rates down to 1/128 of the limit,
# 60 ratio cells; the CVT-TC's EUDC gap +0.06 % against +0.17 % on the board's grid), ten rounds, ECE
# drawn eight times a round (the nominal car and seven randomised ones).
default:
  teacher: baseline:mpc@5          # the MPC over the agent's 5 s preview (plans from the env's exact state)
  teacher_kwargs: {n_actions: 17, n_bins: 60}
  rounds: 10                       # round 0: the teacher drives; then the student drives, the teacher labels
  episodes:                        # per round: cycle -> episodes (the first of a named cycle: the nominal car)
    ECE: 8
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
# with the clutch as a control the MPC branches on both clutch commands and three lock states: 13
# levels on the board's 30 cells (ECE +0.16 %, EUDC +0.05 % at about 7-27 ms a step; 17 levels on 60
# cells: 120 ms), exact ties broken toward holding the ratio (prefer_hold: at the input-shaft floor -1
# and 0 leave the same car; the MPC's fuel is the same to the last digit, its labels far easier to
# fit), sixteen rounds (the validation still fell at twelve)
cvtgym/CVT-TC-LockUp-v2: {teacher_kwargs: {n_actions: 13, n_bins: 30, prefer_hold: true}, rounds: 16}
