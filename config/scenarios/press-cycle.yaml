# The press-cycle recipe config/recipes/press-50kN.yaml on the nominal press: a 50 mm/s approach, pressing a
# 2e7 N/m part (the workpiece of workpiece.yaml, surface at 120 mm) to 50 kN, a 1 s dwell, decompression and
# the return. `pressctl sim --json` adds the cycle's results (docs/cycle.md).
# Units are SI and end each key's name; every key and its range: docs/configuration.md.
description: "press cycle: 50 mm/s approach, 50 kN on a 2e7 N/m part, 1 s dwell, decompress, return (nominal press)"  # -, shown in reports
press_config: ../press.yaml       # -, relative to this file
recipe: ../recipes/press-50kN.yaml  # -, the press cycle run from the trajectory's start position
duration_s: 8.0                   # s, simulated time (the cycle takes about 6.5 s)
seed: 7                           # -, random seed of the sensor noise
metric_start_s: 0.5               # s

trajectory:
  kind: hold                      # -, the ram at rest at start_m until the recipe's first step (at 0 s)
  start_m: 0.02                   # m, start (and initial ram position)

plant:
  substep_s: 2.0e-4               # s, RK4 step inside each 1 ms sample
  valve:
    bandwidth_hz: 80.0            # Hz
    damping: 0.7                  # -
    null_leakage: 3.0e-13         # m^3/(s Pa) per edge
  relief:
    pressure_pa: 1.4e+7           # Pa, cap-side tonnage limiter: 14 MPa x A1 = 70 kN
    chamber: cap                  # cap | rod | both | none

loads:                            # positive force opposes +x
  - type: contact                 # the part: contact spring + damper
    onset_m: 0.12                 # m, its surface
    stiffness_npm: 2.0e+7         # N/m (20 kN per mm)
    damping_nspm: 2.0e+4          # N s/m, only while compressing
computation_delay_samples: 0      # samples
