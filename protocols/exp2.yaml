# Experiment 2 (paper Sec. V.C): comfortable interaction under the MPC safety controller.
# Target-circle game (Fig. 10): the participant pushes the handle to hit every target once, clockwise or
# counter-clockwise from a first target; the robot's own task is to hold the handle at the centre, with the
# condition's peak-force bound in the MPC. Levels: (a) low = identified/2, (b) identified, (c) 2 x identified,
# (d) very high = 250 N. After each condition: Godspeed V (perceived safety) and the comfort continuum.
# Conditions, first targets and hitting directions are drawn per participant: the order is a balanced
# (Williams) Latin square indexed by the participant number, the first target and direction are random.
schema: phri-protocol/1
experiment: exp2
task: targets
version: 1
title: "Experiment 2: comfortable interaction"
seed: 20130502
pilot: false

device:
  backend: sim
  sim: {force_noise_N: 0.05, pos_noise_m: 1.0e-6, vel_noise_mps: 1.0e-4, seed_offset: 0}
  # the CAN adapter is lab configuration, not protocol: CAN_INTERFACE/CAN_CHANNEL/CAN_BITRATE, can.conf or
  # `phri run --can-interface ...` (docs/can-bus.md); a `can:` block here would override them (and enter the hash)

# GPC-MPC of Sec. III with the model of Eq. (4)-(5) (Table I's M, D, K, N, Nc, Nm, lambda), solved every 10 ms
# on a model discretised at the MPC period (the paper: 1 ms; at 1 ms Table I's N = 30 spans only 30 ms, see
# docs/controller.md), q = 1e4 for positions in metres. du limit 20 N per 10 ms step = the paper's 2 N per 1 ms
# (2000 N/s). Per condition the loader's `controller_for` sets u_min/u_max = -/+ peak force and the v/a bounds
# from `constraints`.
controller:
  mpc: {dt: 0.01, N: 30, Nc: 20, Nm: 2, lam: 0.3, q: 10000.0, du_min: -20.0, du_max: 20.0, y_min: -0.1, y_max: 0.1}
  admittance: {enabled: true}
  # the peak-force bound per axis (|u_x|, |u_y| <= F; the felt force can reach sqrt(2) F diagonally), as the
  # identified limit is per axis; `force_bound: norm` bounds |u| <= F instead (docs/controller.md)
  force_bound: axis
  # each solve's increment enters one loop tick (1 ms) after the tick whose state it was solved from: the MPC runs
  # in its own process beside the 1 kHz loop (docs/realtime.md), and pilot, replay and power simulate that timing
  mpc_delay_ticks: 1

# The identified limits of Experiment 1 (Sec. V.B): 12.5 N, 0.6 m/s, 0.3 m/s^2.
# To use your own Exp 1 results replace this block by `constraints_file: ../data/identify/constraints.json`.
constraints: {force_N: 12.5, velocity_mps: 0.6, acceleration_mps2: 0.3}

order: {policy: latin_square}

targets:
  n_targets: 8
  radius_m: 0.06          # circle the target centres lie on (m, device coordinates)
  target_radius_m: 0.0075 # red target circles (m)
  centre_radius_m: 0.006  # blue centre start circle (m)
  timeout_s: 10.0         # a target not hit within 10 s is a miss
  first_target: random    # drawn per condition
  direction: random       # cw / ccw drawn per condition
  return_to_centre: true

procedure:
  welcome: "Thank you for taking part. Please stand in front of the device."
  instructions: "Grasp the handle. Push it to hit the highlighted target, then the next one in the indicated direction. Try each target once."
  break_s: 60
  questionnaires: [godspeed_v, comfort_continuum]
  wait_for_experimenter: true

conditions:
  - {id: a, label: "low (identified/2)", force_scale: 0.5}
  - {id: b, label: "identified", force_scale: 1.0}
  - {id: c, label: "high (2 x identified)", force_scale: 2.0}
  - {id: d, label: "very high", force_N: 250}

display:
  mode: fullscreen
  screen: last          # the participant's monitor: the second on a two-monitor lab PC, the only one on a laptop
  resolution: [1280, 800]
  pixels_per_m: 2500
