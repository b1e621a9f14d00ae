description: >
  pytrebuchet's hinged-counterweight test case (benvb-97/pytrebuchet v1.0.0,
  tests/test_simulation.py, the projectile touching the ground) with pytrebuchet's physics:
  the pivot 5 m above the ground, the distance the landing x from the pivot; the projectile
  slides on the ground until the normal force vanishes, swings in the sling, and is released
  when its velocity angle above the horizontal falls through 45 degrees while it moves
  forwards and upwards; quadratic drag with the Clift-Grace-Weber smooth-sphere Cd(Re) at
  pytrebuchet's air density and viscosity, no wind. SI units.
units: SI
model: {name: hinged_counterweight, preset: pytrebuchet}   # l1 1.75, l2 6.8, l3 6.83, l4 2, h 5, m1 100, m2 4,
                                                            # arm 10.7 kg, Ia 65 about its CG at 2.52 m
parameters:
  release_angle: 45*pi/180   # radians
  rho: 1.225                 # air density, kg/m^3 (pytrebuchet physical_constants.py)
  nu: 1.47e-5                # kinematic viscosity of the air, m^2/s
  diameter: 0.35             # projectile, m
  wind: 0                    # m/s along +x
flight:
  drag: {Cd: clift_grace_weber(Re), diameter: diameter, density: rho, viscosity: nu, wind: wind}
