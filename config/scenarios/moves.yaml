# Fast jerk-limited point-to-point moves on the nominal press (plant = the controllers' model, paper-II's
# realistic sensors): 1 m/s^2 and 20 m/s^3, i.e. 60 times the paper's peak acceleration (trajectory I: 0.016
# m/s^2), with dwells between the moves. It exercises what the paper's slow sine does not: the jerk phases
# (where a lagging velocity estimate shows), velocity up to 0.2 m/s down and 0.15 m/s up, and stops.
# Units are SI and end each key's name; every key and its range: docs/configuration.md.
# Run it: pressctl sim --scenario config/scenarios/moves.yaml --out moves.csv
description: "jerk-limited moves 20 <-> 180 mm at 0.1-0.2 m/s, 1 m/s^2, 20 m/s^3, with dwells, nominal press"  # -, shown in reports
press_config: ../press.yaml       # -, the nominal press and the controllers' gains, relative to this file
duration_s: 8.5                   # s, simulated time (the last move ends at about 7.9 s, then a dwell)
seed: 3                           # -, random seed of the sensor noise
metric_start_s: 0.5               # s, errors are counted from here (the first move starts at 0.5 s)

trajectory:
  kind: moves                     # -, jerk-limited point-to-point moves (7-segment S-curves) from start_m
  start_m: 0.02                   # m, start (and initial ram position), 20 mm below the top end stop
  moves:
    - to_m: 0.02                  # m, no move: settle at the start before the first move
      v_max_mps: 0.1              # m/s, velocity limit (unused: zero distance)
      a_max_mps2: 1.0             # m/s^2, acceleration limit (unused)
      j_max_mps3: 20.0            # m/s^3, jerk limit (unused)
      dwell_s: 0.5                # s, settle time
    - to_m: 0.18                  # m, long fast downstroke, 160 mm
      v_max_mps: 0.2              # m/s, velocity limit
      a_max_mps2: 1.0             # m/s^2, acceleration limit
      j_max_mps3: 20.0            # m/s^3, jerk limit
      dwell_s: 0.5                # s, dwell at the bottom
    - to_m: 0.02                  # m, long fast upstroke, 160 mm (slower: pressure intensification limits it)
      v_max_mps: 0.15             # m/s, velocity limit
      a_max_mps2: 1.0             # m/s^2, acceleration limit
      j_max_mps3: 20.0            # m/s^3, jerk limit
      dwell_s: 0.5                # s, dwell at the top
    - to_m: 0.10                  # m, medium downstroke, 80 mm
      v_max_mps: 0.1              # m/s, velocity limit
      a_max_mps2: 1.0             # m/s^2, acceleration limit
      j_max_mps3: 20.0            # m/s^3, jerk limit
      dwell_s: 0.3                # s, dwell
    - to_m: 0.18                  # m, medium downstroke, 80 mm
      v_max_mps: 0.1              # m/s, velocity limit
      a_max_mps2: 1.0             # m/s^2, acceleration limit
      j_max_mps3: 20.0            # m/s^3, jerk limit
      dwell_s: 0.3                # s, dwell
    - to_m: 0.02                  # m, long upstroke, 160 mm
      v_max_mps: 0.1              # m/s, velocity limit
      a_max_mps2: 1.0             # m/s^2, acceleration limit
      j_max_mps3: 20.0            # m/s^3, jerk limit
      dwell_s: 0.6                # s, final dwell (also the hold to the end of the run)

plant:
  substep_s: 2.0e-4               # s, RK4 step inside each 1 ms sample (accuracy table in docs/model.md)
  cavitation_pa: 0.0              # Pa (gauge), chamber pressure floor
  valve:
    bandwidth_hz: 80.0            # Hz, spool natural frequency (paper: above 80 Hz)
    damping: 0.7                  # -, spool damping ratio
    null_leakage: 3.0e-13         # m^3/(s Pa) per metering edge, laminar (~0.2 L/min at 10 MPa)
    overlap_v: 0.0                # V, spool overlap (dead band)
  relief:
    pressure_pa: 1.4e+7           # Pa, cracking pressure (paper item 7: 14 MPa)
    chamber: cap                  # -, cap | rod | both | none (why cap: docs/model.md)
    flow_gain: 1.0e-9             # m^3/(s Pa) above cracking

sensors:
  position:
    resolution_m: 1.0e-6          # m, quantisation step
    noise_rms_m: 3.0e-7           # m, white noise before quantisation
  pressure:
    range_pa: 2.5e+7              # Pa at 20 mA (4 mA = 0 Pa)
    adc_bits: 16                  # bit over the range (LSB 381 Pa)
    noise_rms_pa: 2500.0          # Pa, white noise

loads: []                         # -, no external force: gravity only
computation_delay_samples: 0      # samples between reading the sensors and the command reaching the valve
