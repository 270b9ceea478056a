# REJECT: a list, not a mapping
# expect: line=11 field=reference
name: bad
description: "a short step scenario"
duration_s: 2.0
plant: {M: 40, D: 30, K: 10}
discretisation: euler
noise_std: 0.0
seed: 1
controller: {dt: 0.1, N: 30, Nc: 20, Nm: 2, lam: 0.3, u_min: -10, u_max: 10}
reference: [0, 5]
human: [{start_s: 0.0, duration_s: 1.0, force_N: 1.0}]
