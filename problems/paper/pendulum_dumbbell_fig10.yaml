description: "Seed 5.1 pendulum dumbbell (correct potential), fig10 case Dw = 18, Du = 13.5, Dv = 0 (paper T = 2.5)"
model:
  name: pendulum_dumbbell
  initial: {u: 0, v: 0, w: pi/2, Du: Du, Dv: Dv, Dw: Dw}
parameters:
  h: 2
  m1: 1
  m2: 1
  Du: 13.5          # initial rate of the reference point along x
  Dv: 0          # ... along y
  Dw: 18          # initial rate of the rod angle
  K: 0
flight:
  drag: {law: linear, K: K}
