description: >
  M1 design: the lever arms l1, l2, the sling l3 and the hanger l4 within +-50 % of the
  paper's values, and the release time within the first swing (t <= 1.3), that throw the container farthest at K = 5, with
  the lever no longer than 6 (l1 + l2 <= 6). Masses and initial angles are the paper's. Later releases (after about 1.4 turns of the arm) reach 278 in an independent search, but only on peaks 1e-4 wide in the lengths, with the container dragged below the ground first: not a machine one can build.
model: {name: vehicle_trebuchet, preset: paper}
parameters: {K: 5, max_lever: 6}
flight: {drag: {law: linear, K: K}}
design:
  variables:
    l1: {lower: 0.5 * 0.65, upper: 1.5 * 0.65}
    l2: {lower: 0.5 * 4.2, upper: 1.5 * 4.2}
    l3: {lower: 0.5 * 2.5, upper: 1.5 * 2.5}
    l4: {lower: 0.5 * 1.5, upper: 1.5 * 1.5}
    t_release: {lower: 0.05, upper: 1.3, guess: 0.9}   # the first swing (see the description)
  maximize: range
  subject_to: [l1 + l2 <= max_lever]
solver: {starts: 24}   # 24 x 16 release-scanned designs; the climbs start from the best of them
expect:   # the range is sharply peaked in the release time and the peaks trade places as the lengths
          # change: 24 starts from 384 release-scanned designs find this; 6, 12, 16 and 48 starts find the
          # same (1 and 3 starts, 48 designs, end on the short-sling peak, 220.74); an
          # independent sympy derivation searched by differential evolution (25,000 throws, two
          # seeds, release times on a 5e-4 grid) finds 232.0341 at l4 = 1.1334 with the same
          # active bounds; Nelder-Mead through launchopt's simulator climbs to 232.0342; CVODES
          # and multiple shooting agree
  l1: {value: 0.975, rtol: 1e-6, source: "upper bound"}
  l2: {value: 5.025, rtol: 1e-6, source: "on l1 + l2 = 6"}
  l3: {value: 3.75, rtol: 1e-6, source: "upper bound"}
  l4: {value: 1.13192317, rtol: 1e-6, source: "24 and 48 starts agree; Nelder-Mead through the simulator 1.131923"}
  t_release: {value: 0.99085556, rtol: 1e-6, source: "24 and 48 starts agree; Nelder-Mead through the simulator 0.990856"}
  range: {value: 232.034241854, rtol: 1e-8, source: "CVODES re-simulation; Nelder-Mead through the simulator 232.03424186"}
