description: "Seed 5.2 example 2 - equal masses 50, pulses Px = 16, Py = 8.24"
model:
  name: dumbbell
  initial: {x: 0, y: 0, w: pi/2}
parameters:
  h: 5
  m1: 50
  m2: 50
  Px: 16          # paper convention: Px = Dx(0)
  Py: 8.24          #                   Py = Dw(0), Dy(0) = 0
  K: 0.05           # paper: ranges 60 / 48 / 42 for K = 0.05 / 10 / 15
launch: {pulses: paper, Px: Px, Py: Py}
flight:
  drag: {law: linear, K: K, split: mass}
