description: "Seed 5.1 pendulum dumbbell (correct potential), fig17 case Dw = 9.25, Du = 9.25, Dv = 9.25 (the paper gives no time)"
model:
  name: pendulum_dumbbell
  initial: {u: 0, v: 0, w: pi/2, Du: Du, Dv: Dv, Dw: Dw}
parameters:
  h: 4
  m1: 1
  m2: 1
  Du: 9.25          # initial rate of the reference point along x
  Dv: 9.25          # ... along y
  Dw: 9.25          # initial rate of the rod angle
  K: 0
flight:
  drag: {law: linear, K: K}
