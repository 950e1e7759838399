# Trajectory I of the paper (eq 37) on a press whose valve flows more than its data sheet says: the flow gain of
# the chamber-1 edges (P->A, A->T) is 1.3x and of the chamber-2 edges (P->B, B->T) 1.35x the model's kqv, as a
# real valve may be (+-10-20 % from the data sheet, per edge, drifting with oil temperature); everything else
# is the nominal press. 24 s (two periods): the controllers start from the model's kqv.
# Units are SI and end each key's name; every key and its range: docs/configuration.md.
# Run it: pressctl compare --scenario config/scenarios/valve-gain-high.yaml
description: "trajectory I, valve flow gain 1.3x / 1.35x the model's (per edge pair), otherwise nominal"  # -, shown in reports
press_config: ../press.yaml       # the nominal press and the controllers' gains, relative to this file
duration_s: 24.0                  # s, simulated time (2 periods of 12 s)
seed: 1                           # -, random seed of the sensor noise
metric_start_s: 0.5               # s, errors are counted from here (the paper's figures skip the start)

trajectory:
  kind: paper                     # x = A sin(2 pi t / T + pi/2) + A + offset
  amplitude_m: 0.06               # m, A = 60 mm
  period_s: 12.0                  # s, T (omega = pi/6 rad/s)
  offset_m: 0.005                 # m, keeps the ram 5 mm off the top end stop the paper's formula touches

plant:
  substep_s: 1.0e-4               # s, RK4 step: the 1.35x valve's laminar pressure mode needs it (|lambda| h = 2.57 at 200 us; pressctl config check)
  cavitation_pa: 0.0              # Pa (gauge), chamber pressure floor
  valve:
    bandwidth_hz: 80.0            # Hz, spool natural frequency (paper: above 80 Hz)
    damping: 0.7                  # -, spool damping ratio
    null_leakage: 3.0e-13         # m^3/(s Pa) per metering edge, laminar (~0.2 L/min at 10 MPa)
    overlap_v: 0.0                # V, spool overlap (dead band)
    gain_a_factor: 1.3             # -, flow gain of the chamber-1 edges / the model's
    gain_b_factor: 1.35             # -, flow gain of the chamber-2 edges / the model's
  relief:
    pressure_pa: 1.4e+7           # Pa, cracking pressure (paper item 7: 14 MPa)
    chamber: cap                  # cap | rod | both | none (why cap: docs/model.md)
    flow_gain: 1.0e-9             # m^3/(s Pa) above cracking

sensors:
  position:
    resolution_m: 1.0e-6          # m, quantisation step
    noise_rms_m: 3.0e-7           # m, white noise before quantisation
  pressure:
    range_pa: 2.5e+7              # Pa at 20 mA (4 mA = 0 Pa)
    adc_bits: 16                  # bit over the range (LSB 381 Pa)
    noise_rms_pa: 2500.0          # Pa, white noise

loads: []                         # no external force: gravity only
computation_delay_samples: 0      # samples between reading the sensors and the command reaching the valve
