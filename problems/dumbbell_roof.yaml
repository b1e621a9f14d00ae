description: >
  The smallest impulses that land the dumbbell's centre of mass on a flat roof 6 high whose
  edge stands 30 away, at the point 40 away (reached descending, clear of the wall), at K = 5
  with at least 3 turns: dumbbell_min_pulse.yaml with a terrain instead of level ground.
model: {name: dumbbell, params: {h: 5, m1: 25, m2: 25}, initial: {x: 0, y: 0, w: pi/2}}
parameters: {K: 5, target: 40, turns: 3, roof: 6, edge: 30}
launch: {pulses: impulse}
flight:
  drag: {law: linear, K: K, split: mass}
  ground: roof*step(x - edge)   # x: the distance, measured as the range is
design:
  variables:
    J1: {lower: 0, upper: 5000, guess: 700}
    J2: {lower: 0, upper: 5000, guess: 700}
  minimize: J1**2 + J2**2
  subject_to: [range == target, revolutions >= turns]
