description: >
  M1 design: the lever arms l1, l2, the sling l3 and the hanger l4 within +-50 % of the
  paper's values, and the release time, that throw the container farthest at K = 5, with
  the lever no longer than 6 (l1 + l2 <= 6). Masses and initial angles are the paper's.
model: {name: vehicle_trebuchet, preset: paper}
parameters: {K: 5, max_lever: 6}
flight: {drag: {law: linear, K: K}}
design:
  variables:
    l1: {lower: 0.5 * 0.65, upper: 1.5 * 0.65}
    l2: {lower: 0.5 * 4.2, upper: 1.5 * 4.2}
    l3: {lower: 0.5 * 2.5, upper: 1.5 * 2.5}
    l4: {lower: 0.5 * 1.5, upper: 1.5 * 1.5}
    t_release: {lower: 0.05, upper: 2.5, guess: 0.9}
  maximize: range
  subject_to: [l1 + l2 <= max_lever]
solver: {starts: 8}
expect:   # single shooting from 8 starts; collocation and CVODES shooting reach the same point;
          # every feasible move of it throws shorter by direct simulation (tests/test_optimize.py)
  l1: {value: 0.975, rtol: 1e-6, source: "upper bound; three transcriptions agree"}
  l2: {value: 5.025, rtol: 1e-6, source: "on l1 + l2 = 6; three transcriptions agree"}
  l3: {value: 1.25, rtol: 1e-6, source: "lower bound; three transcriptions agree"}
  l4: {value: 1.33150051, rtol: 1e-6, source: "three transcriptions agree (RK4 shooting, collocation, CVODES)"}
  t_release: {value: 0.878487579, rtol: 1e-6, source: "three transcriptions agree (RK4 shooting, collocation, CVODES)"}
  range: {value: 220.744843880, rtol: 1e-8, source: "CVODES re-simulation of the collocation optimum"}
