name: fig5_r04
description: "Fig. 5: step reference of 5, human pushes +1 N for 30 steps (Table I as printed)"
claim: "MPC in normal mode tracks the step; the human helps first, then the controller opposes him"
duration_s: 20.0
plant: {M: 40, D: 30, K: 10}
controller: {dt: 0.1, N: 30, Nc: 20, Nm: 2, lam: 0.3, du_min: -2, du_max: 2, u_min: -10, u_max: 10,
             y_min: -6, y_max: 6, v_min: -0.5, v_max: 0.5}
reference: {type: step, at_s: 0.0, from: 0.0, to: 0.4}
human: [{start_s: 0.0, duration_s: 3.0, force_N: 1.0}]
