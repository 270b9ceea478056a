# REJECT: MPC force bound above the device maximum.
# expect: line=21 field=controller.mpc.u_max  (the error names this file, line 21 and the field)
schema: phri-protocol/1
experiment: exp2
task: targets
version: 1
seed: 1
device:
  backend: sim
  can:
    interface: socketcan
    channel: can0
    bitrate: 1000000
controller:
  mpc:
    N: 30
    Nc: 20
    Nm: 2
    lam: 0.3
    u_min: -12.5
    u_max: 1000  # <-- rejected
constraints:
  force_N: 12.5
  velocity_mps: 0.6
  acceleration_mps2: 0.3
order:
  policy: latin_square
targets:
  n_targets: 8
  radius_m: 0.06
  target_radius_m: 0.0075
  centre_radius_m: 0.006
  timeout_s: 10
procedure:
  break_s: 30
  questionnaires: [godspeed_v, comfort_continuum]
display:
  mode: window
  resolution: [1280, 800]
  pixels_per_m: 2500
  colours:
    background: "#202020"
conditions:
  - id: a
    force_scale: 0.5
  - id: b
    force_scale: 1.0
  - id: c
    force_scale: 2.0
  - id: d
    force_N: 250
