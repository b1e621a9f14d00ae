description: Seed 4.1 trebuchet with a vehicle as counterweight, released at t_release
model:
  name: vehicle_trebuchet
  params: {m1: 4000, m2: 50, l1: 0.65, l2: 4.2, l3: 2.5, l4: 1.5}
  initial: {u: pi/2 - 2, v: 2, w: pi/8}  # rates 0: starts from rest
parameters:
  t_release: 0.62   # the paper's rule: release at the maximum of dw/dt
  K: 0
launch: {release: t_release}
flight:
  drag: {law: linear, K: K}
  ground: -l2       # the pivot stands l2 high
