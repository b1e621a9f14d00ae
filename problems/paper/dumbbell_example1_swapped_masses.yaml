description: "Seed 5.2 example 1 with the masses swapped, m1 = 50, m2 = 25 (paper: similar results)"
model:
  name: dumbbell
  initial: {x: 0, y: 0, w: pi/2}
parameters:
  h: 5
  m1: 50
  m2: 25
  Px: 16          # paper convention: Px = Dx(0)
  Py: 16          #                   Py = Dw(0), Dy(0) = 0
  K: 0.05           # paper: results similar to example 1
launch: {pulses: paper, Px: Px, Py: Py}
flight:
  drag: {law: linear, K: K, split: mass}
