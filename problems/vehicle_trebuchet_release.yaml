description: >
  M1 (vehicle as counterweight), the paper's test case: the release time that throws the
  container farthest forward at drag K, landing on the ground y = -l2.
model: {name: vehicle_trebuchet, preset: paper}
parameters: {K: 5}
flight: {drag: {law: linear, K: K}}
design:
  variables:
    t_release: {lower: 0.05, upper: 2.0}
  maximize: range
