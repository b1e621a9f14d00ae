description: >-
  Seed 5.1 as the paper integrated it - eq 8's potential P = -y g (2 m1 + m2) with
  y = h cos w - v (eq 7), i.e. g (2 m1 + m2) times load 2's height: physically wrong,
  kept to reproduce the paper's pictures. Fig. 15 case Dw = Du = 16.
model:
  custom:
    name: paper_pendulum_dumbbell
    title: seed 5.1 pendulum dumbbell with the paper's (wrong) potential, eq 8
    coordinates: [u, v, w]
    parameters: {h: 2, m1: 1, m2: 1}
    points:
      load1: {x: u, y: v, mass: m1}                    # the moving reference point
      load2: {x: u + h*sin(w), y: v - h*cos(w), mass: m2}
    gravity: false                                     # no sum m g y ...
    potential: g*(2*m1 + m2)*(v - h*cos(w))            # ... but eq 8 instead
    initial: {u: 0, v: 0, w: pi/2}
    spin: w
    range_from: launch
    links: [[load1, load2]]
  initial: {Du: Du, Dv: Dv, Dw: Dw}
parameters:
  h: 2
  m1: 1
  m2: 1
  Du: 16
  Dv: 0
  Dw: 16
flight:
  drag: {law: none}
