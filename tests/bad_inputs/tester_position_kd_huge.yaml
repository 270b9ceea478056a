# REJECT: position damping 1e308.
# expect: line=11 field=controller.position.kd  (the error names this file, line 11 and the field)
schema: phri-protocol/1
experiment: exp1
task: pulses
version: 1
seed: 1
controller:
  mpc_enabled: false
  position:
    kd: 1.0e+308  # <-- rejected
order:
  policy: fixed
pulses:
  shape: half_sine
  pulse_s: 0.4
  interval_s: 3.0
  jitter_s: 1.0
  first_onset_s: 3.0
  directions: balanced
  n_pulses: 8
procedure:
  questionnaires: [exp1_force_rating]
stop_on:
  - instrument: exp1_force_rating
    item: force
    values: [4]
conditions:
  - id: "1"
    peak_N: 4
  - id: "2"
    peak_N: 8
  - id: "3"
    peak_N: 12
