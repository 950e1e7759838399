# A press cycle: a fast approach, pressing to 50 kN, a 1 s dwell at 50 kN, decompression, the return stroke.
# Units are SI and end each key's name; every key, its unit and range: docs/configuration.md ("Recipe").
# Check it: pressctl config check config/recipes/press-50kN.yaml; what each step does: docs/cycle.md.
name: press-50kN                   # -, stored with every part
version: 1                         # -, stored with every part
description: "press a part to 50 kN, dwell 1 s, decompress at 200 kN/s, return"  # -, one line
press_config: ../press.yaml        # -, checked against this press when loaded on its own

steps:
  - type: approach                 # position move, fast, with a force limit
    name: approach                 # -, the step's name (results, progress)
    to_m: 0.115                    # m, 5 mm above the part's nominal surface (0.12 m)
    speed_mps: 0.05                # m/s
    accel_mps2: 0.5                # m/s^2
    jerk_mps3: 10.0                # m/s^3
    force_limit_n: 10000.0         # N, a part that is higher than expected is not crushed
    contact_force_n: 2000.0        # N, contact: force above the free-motion force by this, speed dropping
    timeout_s: 5.0                 # s
  - type: press                    # to a force, with a speed limit and a position limit
    name: press                    # -, the step's name (results, progress)
    mode: force                    # force | position
    force_n: 50000.0               # N, setpoint
    to_m: 0.128                    # m, position limit (8 mm below the nominal surface)
    speed_mps: 0.01                # m/s, contact search speed and speed limit
    accel_mps2: 0.5                # m/s^2
    ramp_nps: 1.0e+5               # N/s, peak rate of the force ramp
    profile: sin2                  # sin2 | linear
    contact_force_n: 2000.0        # N
    force_tolerance_n: 250.0       # N, "force reached"
    timeout_s: 5.0                 # s
  - type: hold                     # the dwell at the press force
    name: hold                     # -, the step's name (results, progress)
    mode: force                    # force | position
    dwell_s: 1.0                   # s
  - type: decompress               # the force ramps down before any return
    name: decompress               # -, the step's name (results, progress)
    rate_nps: 2.0e+5               # N/s, peak rate
    to_force_n: 0.0                # N
    tolerance_n: 500.0             # N
    timeout_s: 3.0                 # s
  - type: return                   # the return stroke
    name: return                   # -, the step's name (results, progress)
    to_m: 0.02                     # m
    speed_mps: 0.05                # m/s
    accel_mps2: 0.5                # m/s^2
    jerk_mps3: 10.0                # m/s^3
    timeout_s: 6.0                 # s

evaluation:
  hold_tolerance_n: 500.0          # N, the hold force stays within +-1 % of 50 kN ...
  hold_settle_s: 0.1               # s, ... from 100 ms after it was reached
  windows:
    - name: contact                # where the force first reaches 3 kN: the part's surface
      kind: threshold              # -, pass | block | threshold
      x_min_m: 0.118               # m
      x_max_m: 0.123               # m
      f_min_n: 3000.0              # N, the level
    - name: final-force            # the curve enters from below (loading) and leaves downwards (decompression)
      kind: pass                   # -, pass | block | threshold
      x_min_m: 0.1215              # m
      x_max_m: 0.1235              # m
      f_min_n: 49000.0             # N
      f_max_n: 51000.0             # N
      entry: bottom                # -, left | right | bottom | top | any
      exit: bottom                 # -, ... or none (must end inside)
  values:
    - value: peak_force_n          # -, the largest force of the cycle ...
      min: 49000.0                 # N, ... at least
      max: 51000.0                 # N, ... at most
    - value: cycle_time_s          # -, the cycle time ...
      max: 8.0                     # s, ... at most
