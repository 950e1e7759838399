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
  overrun_fault_slots: 0          # cycles skipped by one overrun that latch LOOP_OVERRUN (0 = never)
  feedback_timeout_cycles: 3      # cycles without a fresh sensor sample -> FEEDBACK_LOST (<= 5)
  command_fail_cycles: 3          # cycles of failed valve-command sends -> COMMAND_LOST
  settle_cycles: 50               # cycles of valid feedback, outputs safe, before `pressctl run` enables
