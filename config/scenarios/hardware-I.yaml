# Trajectory I (eq 37) on a "hardware-like" press: the mismatch-I plant without the load step, plus what a
# real rig adds: Stribeck and seal friction, spool overlap, a slower (60 Hz) valve, one sample of computation
# delay and noisier transducers. 48 s (4 periods).
# Units are SI and end each key's name; every key and its range: docs/configuration.md.
description: "trajectory I, hardware-like: mismatch, Stribeck + seal friction, overlap, 60 Hz valve, 1-sample delay"  # -, shown in reports
press_config: ../press.yaml       # the nominal press (what the controllers know), relative to this file
press:                            # this press's valve data sheet (the controllers know it; plant.valve is the valve)
  valve_overlap_v: 0.05           # V, spool overlap 0.5 % of 10 V (the plant's overlap_v below)
  valve_bandwidth_hz: 60.0        # Hz, the data sheet's -90 deg frequency (the plant's bandwidth_hz below)
duration_s: 48.0                  # s, simulated time
seed: 5                           # -, random seed of the sensor noise
metric_start_s: 0.5               # s, errors are counted from here

trajectory:
  kind: paper                     # eq (37)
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
    bandwidth_hz: 60.0            # Hz, a slower valve than the nominal 80 Hz
    damping: 0.7                  # -
    null_leakage: 3.0e-13         # m^3/(s Pa) per edge
    overlap_v: 0.05               # V, spool overlap (0.5 % of the 10 V stroke): dead band around null
  relief:
    pressure_pa: 1.4e+7           # Pa
    chamber: cap                  # cap | rod | both | none
  friction:
    stribeck_ratio: 1.5           # -, static friction Fs = 1.5 Fco
    stribeck_velocity_mps: 1.0e-3 # m/s, Stribeck velocity
    seal_coefficient: 0.005       # -, seal friction 0.5 % of (p1 A1 + p2 A2), about 200-470 N here

sensors:
  position:
    resolution_m: 1.0e-6          # m
    noise_rms_m: 5.0e-7           # m, more noise than nominal
  pressure:
    range_pa: 2.5e+7              # Pa at 20 mA
    adc_bits: 16                  # bit
    noise_rms_pa: 10000.0         # Pa, 10 kPa rms
    offset_p1_pa: 15000.0         # Pa
    offset_p2_pa: -20000.0        # Pa

loads:                            # positive force opposes +x
  - type: sine                    # a sinusoidal force
    amplitude_n: 1000.0           # N
    frequency_hz: 0.05            # Hz
computation_delay_samples: 1      # samples: the command computed from sample k reaches the valve at k+1
