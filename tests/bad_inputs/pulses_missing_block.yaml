# REJECT: the pulses task without its pulses block.
# expect: line=1 field=pulses  (the error names this file, line 1 and the field)
schema: phri-protocol/1
experiment: exp1
task: pulses
version: 1
seed: 1
controller:
  mpc_enabled: false
order:
  policy: fixed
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
