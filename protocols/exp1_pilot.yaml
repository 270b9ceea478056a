# PILOT variant of exp1.yaml (headless `phri pilot`, simulated participants): same conditions and draws,
# shorter blocks (8 pulses), no breaks. Data go to the pilot tree and are marked pilot.
# Experiment 1 (paper Sec. V.B): identification of the comfortable force limit.
# The device disturbs the participant with force pulses on the two axes while the participant keeps the handle
# at the centre (conflicting goals). Three conditions, 4 / 8 / 12 N peaks, always in the order 1-2-3; after
# each condition the participant rates the force (weak / normal / high / too high). "Too high" ends the session.
# Schedule: the paper's periodic pulses ("disturb a human partner with periodic pulses on the two axes"), identical
# for every participant (no jitter, one listed direction sequence), so the across-participant average of Fig. 8
# (and the identification statistic computed from it) keeps the pulses' shape. The participant still cannot
# predict the next direction. The jittered alternative ("non-predictable way"): set `jitter_s: 1.0` and
# `directions: balanced` (onsets +-1 s and a shuffled sequence drawn per participant, see docs/protocols.md);
# its across-participant average smears the pulses out.
schema: phri-protocol/1
experiment: exp1
task: pulses
version: 1
title: "Experiment 1: comfortable force limit"
seed: 20130501
pilot: true

device:
  backend: sim            # `phri run --device can` switches to the TrustTube over CAN
  sim: {force_noise_N: 0.05, pos_noise_m: 1.0e-6, vel_noise_mps: 1.0e-4, seed_offset: 0}
  # the CAN adapter is lab configuration, not protocol: CAN_INTERFACE/CAN_CHANNEL/CAN_BITRATE, can.conf or
  # `phri run --can-interface ...` (docs/can-bus.md); a `can:` block here would override them (and enter the hash)

# Exp 1 has no MPC: "we predefine the force exerted by the device". The task's pulse force is the motor force on
# the handle (pulse_drive: motor bypasses the admittance and the position loop; the independent limiter still
# applies); the recorded usx/usy and cmdx/cmdy columns are the pulse.
controller:
  mpc_enabled: false
  pulse_drive: motor

order: {policy: fixed}    # "always presented in the order 1-2-3"

pulses:
  shape: half_sine
  pulse_s: 0.4            # pulse duration (s)
  interval_s: 3.0         # nominal onset-to-onset interval (s)
  jitter_s: 0.0           # periodic (the paper); 1.0 = each onset uniformly +-1 s around its nominal time
  first_onset_s: 3.0      # nominal onset of the first pulse (s after the condition starts)
  directions: ["+x", "+y", "-x", "-y", "+x", "+y", "-x", "-y"]   # the same for everyone
  settle_s: 2.0           # quiet time after the last pulse (s)

procedure:
  welcome: "Thank you for taking part. Please grasp the handle and stand in front of the device."
  instructions: "Keep the handle in the middle (on the blue circle). The device will push it; resist and hold it centred."
  break_s: 0
  questionnaires: [exp1_force_rating]
  wait_for_experimenter: false

stop_on:
  - {instrument: exp1_force_rating, item: force, values: [4], action: end_experiment}   # "too high"

conditions:
  - {id: "1", label: "weak disturbance", peak_N: 4}
  - {id: "2", label: "stronger disturbance", peak_N: 8}
  - {id: "3", label: "high disturbance", peak_N: 12}

display:
  enabled: false
  mode: window
  screen: 0
  resolution: [1280, 800]
  pixels_per_m: 2500
