description: "Seed 5.1 pendulum dumbbell (correct potential), fig12 case Dw = 25, Du = 10, Dv = 0 (paper T = 3.4)"
model:
  name: pendulum_dumbbell
  initial: {u: 0, v: 0, w: pi/2, Du: Du, Dv: Dv, Dw: Dw}
parameters:
  h: 2
  m1: 1
  m2: 1
  Du: 10          # initial rate of the reference point along x
  Dv: 0          # ... along y
  Dw: 25          # initial rate of the rod angle
  K: 0
flight:
  drag: {law: linear, K: K}
