# Continuum comfort rating of Kong et al. (2012), paper ref. [18]: a 10 cm line, -100 .. +100.
id: comfort_continuum
version: 1
title: "Comfort"
instructions: "Mark on the line how comfortable the interaction you just had was."
type: continuum
scale: {min: -100, max: 100}
required: true            # must be answered; the marker appears only once the participant places it
items:
  - {id: comfort, left: "very uncomfortable", right: "very comfortable", reverse: false}
scores:
  comfort: {method: mean, items: [comfort], missing: any}
