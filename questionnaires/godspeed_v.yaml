# Godspeed questionnaire, block V (perceived safety); Bartneck, Kulic, Croft & Zoghbi (2009), paper ref. [17].
id: godspeed_v
version: 1
title: "Perceived safety"
instructions: "Please rate your emotional state during the interaction you just had on these scales."
type: semantic_differential
scale: {min: 1, max: 5}
randomize: {item_order: true, pole_side: false}
required: false          # an item may be skipped (stored empty); the scale score is then missing
items:
  - {id: anxious_relaxed, left: "Anxious", right: "Relaxed", reverse: false}
  - {id: agitated_calm, left: "Agitated", right: "Calm", reverse: false}
  - {id: quiescent_surprised, left: "Quiescent", right: "Surprised", reverse: true}
scores:
  perceived_safety:
    method: mean          # mean of the items after reversal (reverse: x -> min + max - x = 6 - x)
    items: [anxious_relaxed, agitated_calm, quiescent_surprised]
    missing: any          # missing when any item is missing; present items are not averaged
