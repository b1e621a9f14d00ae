description: Seed 4.1 trebuchet with a vehicle as counterweight, released at t_release
model:
  name: vehicle_trebuchet
  initial: {u: pi/2 - 2, v: 2, w: pi/8}  # rates 0: starts from rest
parameters:       # named: --set changes any of them
  m1: 4000        # the vehicle (counterweight)
  m2: 50          # the container
  l1: 0.65        # short arm
  l2: 4.2         # long arm
  l3: 2.5         # sling
  l4: 1.5         # counterweight hanger
  t_release: 0.62 # the paper's rule: release at the maximum of dw/dt
  K: 0
launch: {release: t_release}
flight:
  drag: {law: linear, K: K}
  ground: -l2     # the pivot stands l2 high
