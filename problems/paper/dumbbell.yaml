description: Seed 5.2 five-step example - dumbbell h = 5, m1 = m2 = 25, both pulses 8.23, drag K
model:
  name: dumbbell
  initial: {x: 0, y: 0, w: pi/2}        # rod horizontal, load 2 at +x
parameters:
  h: 5
  m1: 25
  m2: 25
  Px: 8.23        # paper convention: Px = Dx(0)
  Py: 8.23        #                   Py = Dw(0), Dy(0) = 0
  K: 5            # paper claims ranges 52 / 42 / 33 for K = 0 / 5 / 10
launch: {pulses: paper, Px: Px, Py: Py}
flight:
  drag: {law: linear, K: K, split: mass}
