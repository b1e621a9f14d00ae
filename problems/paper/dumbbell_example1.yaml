description: "Seed 5.2 example 1 - equal pulses 16, unequal masses m1 = 25, m2 = 50"
model:
  name: dumbbell
  initial: {x: 0, y: 0, w: pi/2}
parameters:
  h: 5
  m1: 25
  m2: 50
  Px: 16          # paper convention: Px = Dx(0)
  Py: 16          #                   Py = Dw(0), Dy(0) = 0
  K: 0.05           # paper: ranges 42 / 32 / 28 for K = 0.05 / 5 / 10
launch: {pulses: paper, Px: Px, Py: Py}
flight:
  drag: {law: linear, K: K, split: mass}
