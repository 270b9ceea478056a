# REJECT: unknown
# expect: line=10 field=controller
name: bad
description: "a short step scenario"
duration_s: 2.0
plant: {M: 40, D: 30, K: 10}
discretisation: euler
noise_std: 0.0
seed: 1
controller: {dt: 0.1, gain: 2}
reference: {type: step, at_s: 0.0, from: 0.0, to: 5.0}
human: [{start_s: 0.0, duration_s: 1.0, force_N: 1.0}]
