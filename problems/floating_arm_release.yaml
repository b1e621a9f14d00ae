description: >
  M2 Floating-Arm Trebuchet, the paper's case: the release time that throws the payload
  farthest at drag K, landing at the payload's starting height.
model: {name: floating_arm}
parameters: {K: 5}
flight: {drag: {law: linear, K: K}}
design:
  variables:
    t_release: {lower: 0.05, upper: 2.0}
  maximize: range
