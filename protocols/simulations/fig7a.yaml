name: fig7a
description: "Fig. 7 (panic mode): y in [-1, 6], step of -5 (Table I as printed)"
claim: "position held near -0.5, close to the bound, with high force peaks"
duration_s: 20.0
plant: {M: 40, D: 30, K: 10}
controller: {dt: 0.1, N: 30, Nc: 20, Nm: 2, lam: 0.3, du_min: -2, du_max: 2, u_min: -10, u_max: 10,
             y_min: -1, y_max: 6, v_min: -0.5, v_max: 0.5}
reference: {type: step, at_s: 0.0, from: 0.0, to: -5.0}
human: [{start_s: 0.0, duration_s: 3.0, force_N: 1.0}]
