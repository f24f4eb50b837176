# Default configuration of the cvtgym ratio-control environments (envs/env_config.py documents
# every key; unknown keys are refused). SI units.
vehicle: thesis                    # configs/vehicles/NAME.yaml
control_period_s: 1.0              # agent decision period (0.1 ... 10 s)
physics_dt_s: null                 # integrator substep; null: the task's measured step (0.05 s cycles, 0.0125 s launches)
preview_s: 5                       # reference preview horizon H (s), 1 Hz samples
action_mode: ratio_rate            # ratio_rate | ratio_target | engine_speed | ool_residual
lockup: never                      # never | schedule | agent (torque converter lock-up)
control: ratio                     # ratio | ratio+throttle
reward:                            # envs/reward.py: the return is minus the fuel, plus terms zero on the trace
  fuel: 1.0                        # per gram of fuel burnt in the step
  tracking: 1.0                    # grams per second per band of error beyond the band (zero inside it)
  progress: 0.1                    # launch tasks: per metre gained
tracking_band_kmh: 2.0
max_tracking_error_kmh: 25.0       # beyond this the run is flagged trace_lost (the episode goes on)
# three disjoint sets (in content: an NEDC is made of ECE and EUDC, FTP-75 of UDDS; checked on load)
train_cycles: [ECE, EUDC, ARTEMIS-MOTORWAY-130, synthetic]     # sampled on reset
validation_cycles: [WLTC, HWFET]   # training keeps the checkpoint that is best on these
test_cycles: [ARTEMIS-URBAN, ARTEMIS-RURAL, JAPAN-10-15, UDDS, US06, FTP-75]   # never seen: results tables
synthetic_duration_s: 600.0
randomize: false                   # domain randomisation on reset
randomization:
  mass_frac: 0.10                  # mass * U(1 - x, 1 + x)
  grade_pct: 2.0                   # grade U(-x, x) percent
  wind_mps: 3.0                    # headwind U(-x, x) m/s
  drag_frac: 0.10                  # C_D * U(1 - x, 1 + x)
launch_duration_s: 20.0            # launch tasks end (truncated) at this time
protection_low_speed_radps: 94.24777960769379   # 900 rpm: raise the ratio below this input speed
