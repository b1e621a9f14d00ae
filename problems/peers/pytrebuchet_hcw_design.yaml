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
