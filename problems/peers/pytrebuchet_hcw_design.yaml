description: >
  The design problem of pytrebuchet's former optimizer (DesignOptimizer, src/pytrebuchet/
  optimization.py): a hinged-counterweight trebuchet with an arm of total length L split by
  the long-arm fraction f (long side f L, short side (1 - f) L), the arm a uniform rod of
  10 kg (inertia m L^2 / 12 about its middle, which lies (2 f - 1) L / 2 from the pivot on the
  long side), a 98.09 kg counterweight on a 2 m hinge, the pivot 5 m high, a 4 kg ball of
  0.35 m; the longest throw over f, the sling length l3 and the release angle. pytrebuchet's
  start rule makes the distance jump where the long arm stops reaching the ground
  (f = h / L = 0.5853): below it the arm starts at 55 degrees from the horizontal. SI units.
units: SI
model:
  name: hinged_counterweight
  params: {l1: (1 - f)*L, l2: f*L, ma: arm_mass, Ia: arm_mass*L^2/12, la: (2*f - 1)*L/2,
           m1: 98.09, l4: 2.0, h: 5.0, m2: 4.0, Iw: 0}
parameters:
  L: 8.542                   # m, the arm's total length
  arm_mass: 10               # kg
  rho: 1.225                 # air density, kg/m^3
  nu: 1.47e-5                # kinematic viscosity of the air, m^2/s
  diameter: 0.35             # m
flight:
  drag: {Cd: clift_grace_weber(Re), diameter: diameter, density: rho, viscosity: nu}
design:
  variables:
    f: {lower: 0.5, upper: 0.9, guess: 0.795}
    l3: {lower: 1, upper: 10, guess: 6.833}
    release_angle: {lower: 25*pi/180, upper: 60*pi/180, guess: 45*pi/180}
  maximize: range
expect:   # an independent global search (our own script beside pytrebuchet's physics, scipy DOP853
          # at 1e-10..1e-13): a grid over (f, l3, angle), Nelder-Mead from the 6 best local maxima;
          # best 161.3919852097 at f 0.5864140969, l3 5.3907235691, 38.9024831 deg, a smooth peak
          # just above the jump at f = h / L = 0.58534. pytrebuchet's own L-BFGS-B stops at the
          # second peak, 161.0833 (f 0.6437), the range there flat along l3 (hence its rtol)
  range: {value: 161.3919852097, rtol: 2e-9, source: "independent global search, DOP853 1e-12/1e-13 agree"}
  f: {value: 0.5864140969, rtol: 1e-6, source: "independent global search"}
  l3: {value: 5.3907235691, rtol: 1e-5, source: "independent global search (flat: 1e-5 in l3 moves the range 1e-10)"}
  release_angle: {value: 0.678989, rtol: 1e-5, source: "independent global search, 38.9024831 degrees"}
