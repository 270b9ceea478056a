name: fig6_reading
description: "Fig. 6: as Fig. 5 with |u| <= 5 N, reading: M, D, K / 20, no v constraint"
claim: "the force bound is active for 12 steps (1.2 s); settling is slower than in Fig. 5"
duration_s: 20.0
plant: {M: 2.0, D: 1.5, K: 0.5}   # Table I's M, D, K divided by 20
controller: {dt: 0.1, N: 30, Nc: 20, Nm: 2, lam: 0.3, du_min: -2, du_max: 2, u_min: -5, u_max: 5,
             y_min: -6, y_max: 6, v_min: -0.5, v_max: 0.5, constrain_v: false}   # Eq. 3 has no velocity row
reference: {type: step, at_s: 0.0, from: 0.0, to: 5.0}
human: [{start_s: 0.0, duration_s: 3.0, force_N: 1.0}]
