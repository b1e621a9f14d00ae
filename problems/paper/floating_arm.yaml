description: Seed 4.2 Floating-Arm Trebuchet, released at t_release
model:
  name: floating_arm
  initial: {u: pi/4, v: 0}
parameters:       # named: --set changes any of them
  m1: 2000        # counterweight on the vertical guide
  m3: 50          # payload (the paper prints m2)
  l1: 3
  l2: 2.57
  l3: 3.6         # sling
  t_release: 1.1  # the paper's moment of maximal du/dt
  K: 0
launch: {release: t_release}
flight:
  drag: {law: linear, K: K}   # ground: the payload's start height
