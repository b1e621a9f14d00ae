description: "Seed 5.2 example 2 with the pulses swapped, Px = 8.24, Py = 16 (paper: same range, more turns)"
model:
  name: dumbbell
  initial: {x: 0, y: 0, w: pi/2}
parameters:
  h: 5
  m1: 50
  m2: 50
  Px: 8.24          # paper convention: Px = Dx(0)
  Py: 16          #                   Py = Dw(0), Dy(0) = 0
  K: 0.05           # paper: same ranges and times as example 2
launch: {pulses: paper, Px: Px, Py: Py}
flight:
  drag: {law: linear, K: K, split: mass}
