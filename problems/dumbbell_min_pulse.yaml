description: >
  Smallest pyro impulses (J1 on load 1 along +x, J2 on load 2 along +y, rod horizontal) that
  land the dumbbell's centre of mass `target` away under linear drag K while it turns at
  least `turns` revolutions (seed 5.2 with h = 5, m1 = m2 = 25).
model: {name: dumbbell, params: {h: 5, m1: 25, m2: 25}, initial: {x: 0, y: 0, w: pi/2}}
parameters: {K: 5, target: 40, turns: 3}
launch: {pulses: impulse}
flight: {drag: {law: linear, K: K, split: mass}}
design:
  variables:
    J1: {lower: 0, upper: 5000, guess: 700}
    J2: {lower: 0, upper: 5000, guess: 700}
  minimize: J1**2 + J2**2
  subject_to: [range == target, revolutions >= turns]
sweep:    # launchopt sweep problems/dumbbell_min_pulse.yaml: every case of this grid is reachable
  grid: {K: 0:15:20, target: 20:60:10}
expect:   # closed form: with mass-split drag the centre of mass obeys eq 14 and w' decays as exp(-K t/M);
          # both constraints active, revolutions(J2) = 3 fixes J2 and range = 40 then fixes J1
  - J1: {value: 717.374776494, rtol: 1e-6, source: "closed form (eq 14, Lambert-W landing, spin decay), bisection"}
    J2: {value: 845.137247890, rtol: 1e-6, source: "closed form (eq 14, Lambert-W landing, spin decay), bisection"}
    range: {value: 40, rtol: 1e-7, source: the constraint}
  - set: {target: 2000}   # beyond what impulses of at most 5000 reach (802 at J1 = J2 = 5000)
    status: out_of_reach
