description: Seed 5.1 pendulum dumbbell (correct potential), fig15 case Dw = 16, Du = 16, Dv = 0 (paper T = 2.17)
model:
  name: pendulum_dumbbell
  initial: {u: 0, v: 0, w: pi/2, Du: Du, Dv: Dv, Dw: Dw}
parameters:
  h: 2
  m1: 1
  m2: 1
  Du: 16          # initial rate of the reference point along x
  Dv: 0
  Dw: 16          # initial rate of the rod angle
  K: 0
flight:
  drag: {law: linear, K: K}
