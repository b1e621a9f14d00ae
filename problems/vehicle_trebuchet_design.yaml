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
