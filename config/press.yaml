# The press of the paper (Table 1), SI units throughout; a key's unit is the end of its name.
# Reference of every key, its unit, range and meaning: docs/configuration.md (`pressctl config reference`).
# Check a file before use: `pressctl config check config/press.yaml`.

press:
  mass_kg: 175.0                  # kg, equivalent moving mass m
  area_cap_m2: 5.0265e-3          # m^2, A1 (Table 1 says 5.0265 "m^2": it is 1e-3 m^2, an 80 mm bore)
  area_rod_m2: 3.0361e-3          # m^2, A2 (~50 mm rod)
  stroke_m: 0.21                  # m, L
  dead_volume_cap_m3: 3.0877e-4   # m^3, V01
  dead_volume_rod_m3: 2.3529e-4   # m^3, V02
  supply_pressure_pa: 2.0e+7      # Pa, ps (20 MPa)
  tank_pressure_pa: 0.0           # Pa, pt
  bulk_modulus_pa: 1.2e+9         # Pa, beta_e: not in the paper; mineral oil, little entrained air (docs/model.md)
  flow_gain: 3.5635e-8            # m^3/(s V Pa^0.5), kqv
  viscous_damping_nspm: 1.0e+5    # N s/m, b
  coulomb_friction_n: 1200.0      # N, Fco
  friction_velocity_mps: 0.002    # m/s, v_s in Fco tanh(v/v_s) (the paper's tanh(x2) is not Coulomb friction)
  gravity_mps2: 9.81              # m/s^2, G = m g acts downwards (+x)
  laminar_dp_pa: 1.0e+5           # Pa, orifice flow is linear below this pressure drop
  valve_max_v: 10.0               # V, command saturation +-10 V
  relief_pressure_pa: 1.4e+7      # Pa, cap-side relief (tonnage limiter, the paper's item 7): recipes are checked against A1 x 14 MPa = 70 kN
  # the valve's data sheet, as the controllers know it (each scenario's plant.valve is the valve itself)
  valve_bandwidth_hz: 80.0        # Hz, -90 deg frequency of the spool (2nd-order model); lag 2 zeta/w = 2.8 ms
  valve_damping: 0.7              # -, zeta of the spool model
  valve_overlap_v: 0.0            # V, spool overlap (dead band); 0 = zero-lap valve (the paper's)
  valve_null_leakage: 3.0e-13     # m^3/(s Pa) per metering edge (about 0.2 L/min at 10 MPa)

sensors:
  position:
    resolution_m: 1.0e-6          # m, 1 um transducer resolution
    noise_rms_m: 3.0e-7           # m
    offset_m: 0.0                 # m
    range_min_m: -0.01            # m
    range_max_m: 0.25             # m
  pressure:
    range_pa: 2.5e+7              # Pa at 20 mA (WIKA S-10 0-250 bar, 4-20 mA)
    adc_bits: 16                  # bit over the range
    noise_rms_pa: 2500.0          # Pa
    offset_p1_pa: 0.0             # Pa
    offset_p2_pa: 0.0             # Pa
    current_min_ma: 3.6           # mA, below: broken wire
    current_max_ma: 21.0          # mA, above: short circuit / overrange

frame_map: frames/canopen-aio.yaml

# CANopen devices for --backend canopen (docs/commissioning-canopen.md): valve, transducers and I/O node
devices:
  canopen: canopen/press-3nodes.yaml   # bus and nodes, relative to this file

# The real-time loop (presscontrol/rt/params.py; `pressctl latency` shows which RT settings took effect).
loop:
  rate_hz: 1000.0                 # Hz, cycle rate
  pacing: timer                   # timer (absolute deadlines, SYNC sent in write) | bus (cycle on the sensor frame)
  bus_timeout_s: 0.002            # s, bus pacing: longest wait for the sensor frame
  spin_us: 100.0                  # us, sleep to deadline - spin_us, then busy-wait
  sched_fifo_priority: 80         # -, SCHED_FIFO priority (0 = do not ask)
  cpu_affinity: []                # -, CPUs for the loop (empty = leave as is)
  mlockall: true                  # -, lock memory (MCL_CURRENT | MCL_FUTURE)
  timer_slack_ns: 1               # ns, prctl(PR_SET_TIMERSLACK) (0 = leave)
  gc_freeze: true                 # -, gc.collect(); gc.freeze(); gc.disable() after start-up
  ring_capacity_cycles: 120000    # cycles kept in the per-cycle ring buffer (2 min at 1 kHz)
  overrun_threshold_us: 0.0       # us, overrun = cycle ends after its deadline + this (0 = one period)
  overrun_fault_slots: 100        # cycles skipped by one overrun (a stall) that latch LOOP_OVERRUN (0 = never)
  feedback_timeout_cycles: 3      # cycles without a fresh sensor sample -> FEEDBACK_LOST (<= 5)
  command_fail_cycles: 3          # cycles of failed valve-command sends -> COMMAND_LOST
  startup_timeout_s: 2.0          # s, the first complete sensor sample must arrive within this
  settle_cycles: 50               # cycles of valid feedback, outputs safe, before `pressctl run` enables

# Controllers (presscontrol/control/gains.py declares every key: `pressctl config reference`).
# Each controller name has its own complete gain set; a key left out takes the declared default of the
# *tuned* record, so the paper's sets are written out in full here.
control:
  velocity_filter_hz: 100.0       # Hz, Butterworth low-pass on the differentiated position
  dp_floor_pa: 2.0e+5             # Pa, floor of the sqrt arguments in the EDO's f2
  hold_decel_mps2: 1.0            # m/s^2, smooth stop when told to hold in motion
  default_controller: edo
  edo:                            # pressctl tune, objective v2 (docs/tuning.md, 2026-12-15: budget 40, seed 1, 8 plants)
    observer_bandwidth_radps: 500.0   # rad/s, w1 = 2 m w_o, k12 = m^2 w_o^2 (overrides w1_nspm, k12)
    k11: 5.0e+5                   # kg N s/m^3
    k2: 100.0                     # -
    k31: 1.0                      # -
    lam_ps: 307.5                 # 1/s, lambda
    lam_i_ps2: 1.0e+4             # 1/s^2, integral term (not in the paper)
    c1_ps: 20.0                   # 1/s
    c2_mps2: 10.0                 # m/s^2 (switching force m c2 = 1750 N)
    phi_mps: 0.02351              # m/s, tanh boundary layer (K = c1 + c2/phi = 445 1/s)
    c3_ps: 226.4                  # 1/s, force loop
    b0_nspm: 1.0e+5               # N s/m, b_hat(0)
    b_min_nspm: 5.0e+4            # N s/m, projection: 0.5 b (the declared spread; null = 0.5 x press b)
    b_max_nspm: 2.0e+5            # N s/m, 2 b
    d_min_n: null                 # N, projection (12); null: from the press, A1 pt - A2 ps + G - Fc = -59.9 kN
    d_max_n: null                 # N; null: A1 ps - A2 pt + G + Fc = 103.4 kN (a workpiece is a legitimate load)
    flow_window_s: 0.1634         # s, window of the valve flow-gain/leakage estimate (edo.py; null: off)
    velocity_observer_radps: null  # rad/s, model-based velocity estimate (no filter lag; better on fast moves, worse with model errors: edo.py); null = the filtered x2
  edo_paper:                      # the paper's Table 2, literally; sgn(s)
    observer_bandwidth_radps: null # use w1_nspm and k12 as written
    w1_nspm: 6000.0               # N s/m (observer pole w1/m = 34 rad/s)
    k12: 8.0                      # kg N/m (d_hat inert: time constant ~1e5 s)
    k11: 5.0e+5                   # kg N s/m^3
    k2: 100.0                     # -
    k31: 1.0                      # -
    lam_ps: 60.0                  # 1/s
    lam_i_ps2: 0.0                # 1/s^2 (none in the paper)
    c1_ps: 20.0                   # 1/s
    c2_mps2: 10.0                 # m/s^2
    phi_mps: 0.0                  # m/s, 0 = literal sgn(s)
    c3_ps: 150.0                  # 1/s
    b0_nspm: 1.0e+5               # N s/m
    flow_window_s: null           # no flow-gain/leakage estimate (not in the paper)
    disturbance_rate: false       # -, no ramp-tracking observer
  arc:                            # pressctl tune (docs/tuning.md, 2026-12-15; the second objective's set lost on the held-out runs, so not taken)
    k1_per_s: 136.8               # 1/s
    k2_per_s: 284.4               # 1/s (k2s = m k2)
    k3_per_s: 466.4               # 1/s
    w3_m_per_n: 5.139e-8          # m/N
    gamma_b: 1.0e+7               # N s^2/m^3
    gamma_d: 1.377e+7             # N/m
  arc_soft:                       # softer: robust to a 25 Hz valve
    k1_per_s: 100.0               # 1/s
    k2_per_s: 300.0               # 1/s
    k3_per_s: 200.0               # 1/s
  pid:                            # (39)
    kp_v_per_m: 2300.0            # V/m
    ki_v_per_m_s: 100.0           # V/(m s)
    kd_v_s_per_m: 10.0            # V s/m
  pid_e:                          # (40)
    kp_v_per_m: 1800.0            # V/m
    ki_v_per_m_s: 300.0           # V/(m s)
    kd_v_s_per_m: 10.0            # V s/m
  pid_ff:                         # pressctl tune (docs/tuning.md, 2026-12-15; the second objective's set lost on the held-out runs, so not taken)
    kp_v_per_m: 4610.0            # V/m
    ki_v_per_m_s: 8.227e+4        # V/(m s)
    kd_v_s_per_m: 1.015           # V s/m
    feedforward: true

# Safety monitors (presscontrol/safety/params.py: every key, its range and why the defaults never trip on the
# shipped scenarios). Every fault latches; `pressctl reset` clears it once its cause is gone.
# Reactions: safe (valve null + holding valve closed) | hold (closed-loop hold at the present position);
# a fault that takes away the feedback (transducer, frozen, feedback lost, invalid measurement) can only be safe.
safety:
  enabled: true                   # -, run the monitors every cycle
  following_error_m: 2.0e-3       # m, e0 in e_max = e0 + k_v |v1d|
  following_error_per_speed_s: 0.05  # s, k_v (3.6 mm at 31 mm/s)
  following_error_delay_cycles: 5    # cycles above e_max before FOLLOWING_ERROR
  p1_max_pa: 2.1e+7               # Pa, cap side (ps + 1 MPa; the shipped scenarios peak at 14.1 MPa)
  p2_max_pa: 2.1e+7               # Pa, rod side (ps + 1 MPa; 17.6 MPa peak, intensification on the upstroke)
  pressure_delay_cycles: 3        # cycles above p1_max_pa / p2_max_pa
  force_max_n: 1.05e+5            # N, pressing force A1 p1 - A2 p2 (the tonnage limit: lower it for a tool)
  force_min_n: -7.0e+4            # N, pulling force (negative)
  force_delay_cycles: 3           # cycles outside the force window
  velocity_max_mps: 0.15          # m/s, |x2_est| limit
  velocity_delay_cycles: 20       # cycles above velocity_max_mps (why 20: docs/operating.md, Faults)
  pressure_margin_pa: 5.0e+5      # Pa, plausible reading in [-margin, range + margin] (broken wire reads -6.25 MPa)
  position_margin_m: 5.0e-3       # m, plausible reading in [-margin, stroke + margin]
  transducer_delay_cycles: 3      # cycles of implausible readings
  x1_emcy_code: 0x7301            # -, EMCY code of a position transducer fault from the I/O node (0 = none)
  p1_emcy_code: 0x7302            # -, EMCY code of a p1 transducer fault (broken wire, short)
  p2_emcy_code: 0x7303            # -, EMCY code of a p2 transducer fault
  frozen_x1_cycles: 100           # fresh samples unchanged (< 1 LSB) while |v1d| >= frozen_v_min_mps (0 = off)
  frozen_p_cycles: 250            # likewise for p1, p2 (0 = off)
  frozen_v_min_mps: 2.0e-3        # m/s, the ram should move
  frozen_u_min_v: 0.0             # V, |u| that also counts as moving (0 = off)
  plausibility_force_tol_n: 1500.0  # N, at rest |A1 p1 - A2 p2 + m g - load| above this: PRESSURE_IMPLAUSIBLE (0 = off)
  plausibility_load_n: 0.0        # N, known force at rest besides m g (+ opposes +x)
  plausibility_x_min_m: 0.002     # m, judged only at rest between x_min ...
  plausibility_x_max_m: 0.1       # m, ... and x_max (above the tool's working zone: no contact)
  plausibility_rest_band_m: 1.0e-4  # m, at rest: within this band for rest_cycles (<= 0.5 mm/s)
  plausibility_rest_cycles: 200   # cycles at rest before the balance is judged
  plausibility_delay_cycles: 5    # judged cycles outside the tolerance
  feedback_lost_reaction: safe
  measurement_invalid_reaction: safe
  following_error_reaction: safe
  p1_over_pressure_reaction: safe
  p2_over_pressure_reaction: safe
  over_force_reaction: safe
  over_speed_reaction: safe
  p1_transducer_reaction: safe
  p2_transducer_reaction: safe
  x1_transducer_reaction: safe
  p1_frozen_reaction: safe
  p2_frozen_reaction: safe
  x1_frozen_reaction: safe
  heartbeat_lost_reaction: safe
  status_pdo_lost_reaction: safe
  pressure_implausible_reaction: safe
