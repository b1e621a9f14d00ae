description: "Seed 5.2 example 3 - Px = 27, Py = 5, K = 15, rod length h = 3, 9 or 15"
model:
  name: dumbbell
  initial: {x: 0, y: 0, w: pi/2}
parameters:
  h: 3
  m1: 50
  m2: 50
  Px: 27          # paper convention: Px = Dx(0)
  Py: 5          #                   Py = Dw(0), Dy(0) = 0
  K: 15           # paper: range 40 and flight time 3.8 regardless of h
launch: {pulses: paper, Px: Px, Py: Py}
flight:
  drag: {law: linear, K: K, split: mass}
