description: >
  Smallest pyro impulses (J1 on load 1 along +x, J2 on load 2 along +y, rod horizontal) that
  land the dumbbell's centre of mass within `tol` of `target` and turn it at least `turns`
  revolutions for every drag K from 4 to 6 (five scenarios): the drag at a fire is not known
  to the digit (seed 5.2 with h = 5, m1 = m2 = 25, mass-split linear drag).
model: {name: dumbbell, params: {h: 5, m1: 25, m2: 25}, initial: {x: 0, y: 0, w: pi/2}}
parameters: {K: 5, target: 40, tol: 2, turns: 3}
launch: {pulses: impulse}
flight: {drag: {law: linear, K: K, split: mass}}
design:
  variables:
    J1: {lower: 0, upper: 5000, guess: 700}
    J2: {lower: 0, upper: 5000, guess: 700}
  minimize: J1**2 + J2**2
  subject_to: [range >= target - tol, range <= target + tol, revolutions >= turns]
  scenarios: {K: 4:6:5}   # every constraint holds at K = 4, 4.5, 5, 5.5 and 6
expect:   # closed form: with mass-split drag the centre of mass obeys eq 14 and w' decays as exp(-K t/M);
          # the heaviest drag binds: revolutions(J2, K=6) = 3 fixes J2, range(J1, J2, K=6) = 38 then J1
  J1: {value: 696.534840787, rtol: 1e-6, source: "closed form at K = 6 (eq 14, Lambert-W landing, spin decay), bisection"}
  J2: {value: 863.774502153, rtol: 1e-6, source: "closed form at K = 6 (eq 14, Lambert-W landing, spin decay), bisection"}
