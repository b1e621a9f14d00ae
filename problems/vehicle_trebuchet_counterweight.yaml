description: >
  The lightest counterweight (vehicle mass m1) with which M1 throws the paper's container
  (m2 = 50) at least `target` forward at K = 5, the release time chosen with it.
model: {name: vehicle_trebuchet, preset: paper}
parameters: {K: 5, target: 100}
flight: {drag: {law: linear, K: K}}
design:
  variables:
    m1: {lower: 500, upper: 8000, guess: 4000}
    t_release: {lower: 0.05, upper: 2.5}
  minimize: m1
  subject_to: [range >= target]
