# The identification stroke (config/recipes/identify.yaml) offline, on a press that differs from the model in
# config/press.yaml the way a new press does: unequal valve edges, an overlapped spool, softer oil, more
# friction with a Stribeck peak, a heavier tool. `pressctl identify` should find these values again:
#   pressctl sim --scenario config/scenarios/identify.yaml --out stroke.csv
#   pressctl identify --csv stroke.csv --out identified.yaml
# Units are SI and end each key's name; every key and its range: docs/configuration.md.
description: "identification stroke on a press unlike its model: edges 1.15/0.85, overlap 0.05 V, beta x0.8, friction x1.4, mass x1.2"  # -
press_config: ../press.yaml       # -, the nominal press (the model identify starts from), relative to this file
identify: ../recipes/identify.yaml  # -, run this stroke instead of a controller
duration_s: 17.0                  # s, the stroke's 16.8 s and a little
seed: 13                          # -, random seed of the sensor noise
metric_start_s: 0.5               # s

trajectory:
  kind: hold                      # -, not used by the stroke; the plant starts at the window centre
  start_m: 0.105                  # m

plant:
  initial_position_m: 0.105       # m, the window centre
  substep_s: 2.0e-4               # s
  deviations:                     # plant value / nominal value
    mass_factor: 1.2              # -, a heavier tool
    damping_factor: 1.4           # -, viscous friction
    bulk_modulus_factor: 0.8      # -, some entrained air
    coulomb_factor: 1.4           # -, tighter seals
  valve:
    bandwidth_hz: 80.0            # Hz (the data sheet's; identify takes it as known)
    damping: 0.7                  # -
    null_leakage: 4.0e-13         # m^3/(s Pa) per edge
    overlap_v: 0.05               # V, spool overlap
    gain_a_factor: 1.15           # -, P->A, A->T edges
    gain_b_factor: 0.85           # -, P->B, B->T edges
  friction:
    stribeck_ratio: 1.3           # -, static friction 1.3 x Coulomb
    stribeck_velocity_mps: 1.0e-3 # m/s

sensors:
  position:
    resolution_m: 1.0e-6          # m
    noise_rms_m: 5.0e-7           # m
  pressure:
    range_pa: 2.5e+7              # Pa at 20 mA
    adc_bits: 16                  # bit
    noise_rms_pa: 10000.0         # Pa, 10 kPa rms (offsets zeroed by the sensor check, docs/commissioning.md)

loads: []                         # -, gravity only
computation_delay_samples: 0      # samples
