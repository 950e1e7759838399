# Trajectory II (eq 38) on a press that differs from the controllers' model, with load disturbances:
# plant mass +30 %, viscous damping -25 %, bulk modulus -30 %, Coulomb friction +25 %, pressure-transducer
# zero offsets, a 5 kN load step (on at 2 s, stays on) and a 1 kN 0.05 Hz sinusoidal load.
# Units are SI and end each key's name; every key and its range: docs/configuration.md.
description: "trajectory II, plant/model mismatch, 5 kN step on at 2 s + 1 kN 0.05 Hz sine"  # -, shown in reports
press_config: ../press.yaml       # the nominal press (what the controllers know), relative to this file
duration_s: 6.0                   # s, simulated time (trajectory II: 120 -> 0 mm)
seed: 3                           # -, random seed of the sensor noise
metric_start_s: 0.5               # s, errors are counted from here
step_window_s: 0.3                # s, "outside steps" metrics exclude this long after each load step edge

trajectory:
  kind: paper                     # eq (38): (37) over 0-6 s
  amplitude_m: 0.06               # m
  period_s: 12.0                  # s
  offset_m: 0.005                 # m, off the top end stop

plant:
  substep_s: 2.0e-4               # s, RK4 step inside each 1 ms sample
  deviations:                     # plant value / nominal value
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
    offset_p1_pa: 15000.0         # Pa, cap-side transducer zero offset (+15 kPa)
    offset_p2_pa: -20000.0        # Pa, rod-side transducer zero offset (-20 kPa)

loads:                            # positive force opposes +x (resists the downstroke)
  - type: step                    # a force step
    force_n: 5000.0               # N
    on_s: 2.0                     # s
  - type: sine                    # a sinusoidal force
    amplitude_n: 1000.0           # N
    frequency_hz: 0.05            # Hz
    phase_rad: 0.0                # rad
computation_delay_samples: 0      # samples
