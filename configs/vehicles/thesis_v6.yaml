# The thesis vehicle with the acceleration-study engine: the 3.0 L V6 of ADVISOR FC_SI102_emis
# stands in for the thesis' Ford Taurus 3.0 L V6 map, which is not public.
# SI units; human-readable values in the comments. Omitted keys keep the defaults of
# envs/physics/params.py, which are these same thesis values.
name: thesis_v6
source: >-
  METU MSc thesis (2003) "Dynamic simulation and performance optimization of a car with
  continuously variable transmission": vehicle (m = 1300 kg, r = 0.3273 m, i_fd = 4.125,
  eta_fd = 0.98, A_f = 1.9 m^2, C_D = 0.30, rho = 1.227, b = 1.5e-5 h/km of f_r = a + b V (radial
  tyres), 5 km/h headwind), CVT span 2.326-0.434, CVPST and automatic ratios; the rolling
  coefficient a = 0.015 is SPEC 1.1's default (the thesis gives no value). Engine FC_SI95 and
  converter TX_AUTO4 from NREL ADVISOR; this file swaps in the 3.0 L V6 FC_SI102_emis map (envs/data/SOURCES.md).
vehicle:
  mass_kg: 1300.0
  rotating_mass_factor: 1.034
  wheel_radius_m: 0.3273
  final_drive_ratio: 4.125
  final_drive_eff: 0.98
  frontal_area_m2: 1.9
  drag_coeff: 0.30
  air_density_kgpm3: 1.227
  rolling_coeff_a: 0.015           # SPEC 1.1's default (the thesis gives no value)
  rolling_coeff_b_spm: 5.4e-5      # 1.5e-5 h/km
  grade_pct: 0.0
  wind_mps: 1.3888888888888888     # 5 km/h headwind
engine:
  map: fc_si102_v6
  # the map's low-speed "full load" comes from transient FTP testing (67.8 N m at 1230 rpm, 31 % of
  # peak): below its plateau the full-load curve takes the measured Saturn 1.9 L curve's shape
  # (envs/physics/engine.py, "Full load at low speed")
  full_load_low_speed: fc_si95_shape
  idle_speed_radps: 78.53981633974483        # 750 rpm
  fuel_cutoff_speed_radps: 125.66370614359172 # 1200 rpm
torque_converter:
  map: advisor_auto4
  lockup: never                    # the thesis never locks the converter
cvt:
  ratio_min: 0.434
  ratio_max: 2.326
  ratio_rate_limit_ps: 1.0         # no citable number; assumption (SOURCES.md, "Not found")
cvpst:
  sun_ring_ratio: 0.373
  countershaft_ratio: 0.44
  variator_ratio_min: 0.4
  variator_ratio_max: 2.5
  stepup_ratios: [1.108, 0.413]
  overall_ratio_min: 0.69
  overall_ratio_max: 2.77
automatic:
  gear_ratios: [2.77, 1.54, 1.00, 0.69]
  gearbox_eff: 0.96
