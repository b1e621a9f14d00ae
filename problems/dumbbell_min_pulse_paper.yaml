description: >
  The dumbbell minimum-pulse problem in the paper's convention: the pulses are the initial
  rates Px = Dx(0) and Py = Dw(0) (Dy(0) = 0), minimize Px^2 + Py^2 so that the centre of
  mass lands `target` away under linear drag K with at least `turns` revolutions.
model: {name: dumbbell, params: {h: 5, m1: 25, m2: 25}, initial: {x: 0, y: 0, w: pi/2}}
parameters: {K: 5, target: 40, turns: 3}
launch: {pulses: paper}
flight: {drag: {law: linear, K: K, split: mass}}
design:
  variables:
    Px: {lower: 0, upper: 100, guess: 15}
    Py: {lower: 0, upper: 100, guess: 15}
  minimize: Px**2 + Py**2
  subject_to: [range == target, revolutions >= turns]
expect:   # closed form: vx = Px, vy = m2 h Py / M (eq 14 with Lambert-W landing), w' = Py exp(-K t/M);
          # only the range is active: golden-section search of Px(Py)^2 + Py^2 along range = 40
  Px: {value: 11.0334391055, rtol: 1e-6, source: "closed form along range = 40, golden-section search"}
  Py: {value: 9.49469488701, rtol: 1e-6, source: "closed form along range = 40, golden-section search"}
  revolutions: {value: 5.47835578721, rtol: 1e-6, source: "closed form at that optimum (the spin constraint is slack)"}
