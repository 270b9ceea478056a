name: fig7b
description: "Fig. 7 tuned: lambda = 0.7, Nc = 50, N = 50"
claim: "force peaks drop drastically and p reaches the bound -1"
duration_s: 20.0
plant: {M: 40, D: 30, K: 10}
controller: {dt: 0.1, N: 50, Nc: 50, Nm: 2, lam: 0.7, du_min: -2, du_max: 2, u_min: -10, u_max: 10,
             y_min: -1, y_max: 6, v_min: -0.5, v_max: 0.5}
reference: {type: step, at_s: 0.0, from: 0.0, to: -5.0}
human: [{start_s: 0.0, duration_s: 3.0, force_N: 1.0}]
