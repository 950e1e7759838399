# press-cycle.yaml on the mismatch-II plant (what the controllers know is the nominal press): mass +30 %,
# viscous damping -25 %, bulk modulus -30 %, Coulomb friction +25 %, pressure-transducer zero offsets
# (+15 kPa cap, -20 kPa rod: the measured force reads 135 N high), the 80 Hz valve with null leakage.
# Units are SI and end each key's name; every key and its range: docs/configuration.md.
description: "press cycle (50 kN on a 2e7 N/m part) on the mismatch-II plant"  # -, shown in reports
press_config: ../press.yaml       # -, the nominal press (what the controllers know), relative to this file
recipe: ../recipes/press-50kN.yaml  # -, the press cycle
duration_s: 8.0                   # s
seed: 3                           # -
metric_start_s: 0.5               # s

trajectory:
  kind: hold                      # -, at rest at start_m until the recipe starts
  start_m: 0.02                   # m

plant:
  substep_s: 2.0e-4               # s
  deviations:                     # plant value / nominal value (mismatch-II)
    mass_factor: 1.3              # -, m +30 %
    damping_factor: 0.75          # -, b -25 %
    bulk_modulus_factor: 0.7      # -, beta_e -30 %
    coulomb_factor: 1.25          # -, Fco +25 %
  valve:
    bandwidth_hz: 80.0            # Hz
    damping: 0.7                  # -
    null_leakage: 3.0e-13         # m^3/(s Pa) per edge
  relief:
    pressure_pa: 1.4e+7           # Pa
    chamber: cap                  # cap | rod | both | none

sensors:
  position:
    resolution_m: 1.0e-6          # m
    noise_rms_m: 3.0e-7           # m
  pressure:
    range_pa: 2.5e+7              # Pa at 20 mA
    adc_bits: 16                  # bit
    noise_rms_pa: 2500.0          # Pa
    offset_p1_pa: 15000.0         # Pa, cap-side transducer zero offset
    offset_p2_pa: -20000.0        # Pa, rod-side transducer zero offset

loads:                            # positive force opposes +x
  - type: contact                 # the part
    onset_m: 0.12                 # m
    stiffness_npm: 2.0e+7         # N/m
    damping_nspm: 2.0e+4          # N s/m
computation_delay_samples: 0      # samples
