# Experiment 1 rating of the disturbance force (paper Sec. V.B): four ordered categories.
id: exp1_force_rating
version: 1
title: "Force rating"
instructions: "How did you perceive the force of the device in the last block?"
type: categorical
required: true
options:
  - {value: 1, label: "weak"}
  - {value: 2, label: "normal"}
  - {value: 3, label: "high"}
  - {value: 4, label: "too high (not controllable)"}
items:
  - {id: force, left: "", right: "", reverse: false}
scores:
  force: {method: mean, items: [force], missing: any}
