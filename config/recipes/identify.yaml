# The identification stroke (commissioning, docs/commissioning.md): steps, slow ramps through null and chirps of
# the valve command in both directions, at low speed, with the ram kept inside a position window. Run it
# offline with `pressctl sim --scenario config/scenarios/identify.yaml --out stroke.csv`, then fit the model
# with `pressctl identify --csv stroke.csv`. 16.8 s in all (the guard's pauses come on top).
# Units are SI and end each key's name; check it with `pressctl config check config/recipes/identify.yaml`.
identify:
  description: "identification stroke: steps +-0.25..1.2 V, ramps through null, chirps 0.5-40 Hz, window 65-145 mm"
  centre_m: 0.105                 # m, window centre (mid-stroke: the hydraulic stiffness is lowest here)
  window_m: 0.04                  # m, half-width: the ram stays in 65..145 mm (soft limits 5..205 mm)
  settle_s: 0.5                   # s, position loop only, before and after the excitation
  guard_gain_v_per_m: 20.0        # V/m, light position loop (about 0.4 rad/s): keeps the ram from walking away
  guard_limit_v: 0.3              # V, limit of that loop's share of the command
  return_gain_v_per_m: 100.0      # V/m, outside the window: excitation paused, brought back at this gain
  max_command_v: 1.3              # V, no command beyond this (49 mm/s with the flow gain + 30 %, 38 mm/s nominal)
  max_speed_mps: 0.05             # m/s, checked against the model's speed per volt at load time
  segments:
    # doublets (a step each way): flow gain per edge, mass and bulk modulus from the transients
    - {type: step, level_v: 0.25, duration_s: 0.4}      # V, s
    - {type: step, level_v: -0.25, duration_s: 0.4}
    - {type: hold, duration_s: 0.3}
    - {type: step, level_v: -0.6, duration_s: 0.4}
    - {type: step, level_v: 0.6, duration_s: 0.4}
    - {type: hold, duration_s: 0.3}
    - {type: step, level_v: 1.2, duration_s: 0.3}
    - {type: step, level_v: -1.2, duration_s: 0.3}
    - {type: hold, duration_s: 0.3}
    - {type: step, level_v: -1.2, duration_s: 0.3}
    - {type: step, level_v: 1.2, duration_s: 0.3}
    - {type: hold, duration_s: 0.3}
    # slow ramps through null: the overlap (dead band), the null leakage, Coulomb and static friction
    - {type: ramp, from_v: -0.3, to_v: 0.3, duration_s: 1.5}
    - {type: ramp, from_v: 0.3, to_v: -0.3, duration_s: 1.5}
    - {type: hold, duration_s: 0.3}
    # chirps: viscous friction and mass over frequency, bulk modulus from the pressure response
    - {type: chirp, amplitude_v: 0.8, offset_v: 0.0, f0_hz: 0.5, f1_hz: 20.0, duration_s: 5.0}
    - {type: chirp, amplitude_v: 1.2, offset_v: 0.0, f0_hz: 2.0, f1_hz: 40.0, duration_s: 3.0}
    - {type: hold, duration_s: 0.5}
