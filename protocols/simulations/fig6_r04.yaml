name: fig6_r04
description: "Fig. 6: as Fig. 5 with |u| <= 5 N (Table I as printed)"
claim: "the force bound is active for 12 steps (1.2 s); settling is slower than in Fig. 5"
duration_s: 20.0
plant: {M: 40, D: 30, K: 10}
controller: {dt: 0.1, N: 30, Nc: 20, Nm: 2, lam: 0.3, du_min: -2, du_max: 2, u_min: -5, u_max: 5,
             y_min: -6, y_max: 6, v_min: -0.5, v_max: 0.5}
reference: {type: step, at_s: 0.0, from: 0.0, to: 0.4}
human: [{start_s: 0.0, duration_s: 3.0, force_N: 1.0}]
