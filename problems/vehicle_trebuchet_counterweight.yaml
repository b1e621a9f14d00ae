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
expect:   # brute force through the simulator: for each m1 the best release by a grid of 69 release
          # times and a golden-section polish (CVODES rtol 1e-12), then a secant on m1 for best range = 100
  m1: {value: 2940.89101860, rtol: 1e-6, source: "brute-force release search per m1 + secant on m1 (simulate)"}
  t_release: {value: 0.94621129, rtol: 1e-6, source: "brute-force release search per m1 + secant on m1 (simulate)"}
  range: {value: 100, rtol: 1e-7, source: the active constraint}
