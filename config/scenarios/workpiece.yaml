# A pressing cycle against a workpiece: jerk-limited moves down onto a part modelled as a contact spring that
# pushes back once the ram passes onset_m, a dwell under load, and the return stroke.
# Units are SI and end each key's name; every key and its range: docs/configuration.md.
description: "press onto a 2e7 N/m workpiece at 120 mm: 2.5 mm into it (about 50 kN), dwell, return"  # -, shown in reports
press_config: ../press.yaml       # relative to this file
duration_s: 12.0                  # s, simulated time
seed: 7                           # -, random seed of the sensor noise
metric_start_s: 0.5               # s

trajectory:
  kind: moves                     # jerk-limited point-to-point moves from start_m
  start_m: 0.02                   # m, start (and initial ram position)
  moves:
    - to_m: 0.115                 # m, fast approach to 5 mm above the part
      v_max_mps: 0.05             # m/s
      a_max_mps2: 0.5             # m/s^2
      j_max_mps3: 10.0            # m/s^3
      dwell_s: 0.2                # s
    - to_m: 0.1225                # m, slow pressing stroke: 2.5 mm into the part
      v_max_mps: 0.005            # m/s
      a_max_mps2: 0.1             # m/s^2
      j_max_mps3: 5.0             # m/s^3
      dwell_s: 2.0                # s, hold under load
    - to_m: 0.02                  # m, return stroke
      v_max_mps: 0.05             # m/s
      a_max_mps2: 0.5             # m/s^2
      j_max_mps3: 10.0            # m/s^3
      dwell_s: 0.5                # s

plant:
  substep_s: 2.0e-4               # s, RK4 step inside each 1 ms sample
  relief:
    pressure_pa: 1.4e+7           # Pa, cap-side tonnage limiter: 14 MPa x A1 = 70 kN
    chamber: cap                  # cap | rod | both | none

loads:                            # positive force opposes +x
  - type: contact                 # a workpiece: contact spring + damper
    onset_m: 0.12                 # m, where the tool touches the part
    stiffness_npm: 2.0e+7         # N/m, part stiffness (20 kN per mm)
    damping_nspm: 2.0e+4          # N s/m, acts only while compressing
computation_delay_samples: 0      # samples
