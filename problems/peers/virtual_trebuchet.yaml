description: >
  Virtual Trebuchet's default machine (peterolson/VirtualTrebuchet, static/simulator.js; the
  saved default link, in SI as the simulator receives it) with its physics: the long arm's tip
  on the ground behind the pivot, the weight hanging, the sling flat on the ground pointing
  forwards; the projectile (a baseball) slides on the ground until the normal force
  vanishes, swings in the sling and is released when its velocity angle falls through the
  release angle; quadratic drag relative to the air with Virtual Trebuchet's air density and
  viscosity and its baseball Cd(Re) table, linear in Re between Re_k = 0.2*10^(k/10),
  24/Re below it, its last value above; the distance is the landing x from the pivot. SI units.
units: SI
model: {name: hinged_counterweight, preset: virtual_trebuchet}   # counterweight with its own inertia
parameters:
  release_angle: 45*pi/180     # radians
  air_density: 1.275           # kg/m^3 (simulator.js: AirDensity)
  viscosity: 1.544e-5          # m^2/s (simulator.js: KinimaticViscosity)
  diameter: 0.0758952          # the baseball, m
  wind: 0                      # m/s along +x
flight:
  drag:
    density: air_density
    viscosity: viscosity
    diameter: diameter
    wind: wind
    Cd:
      below: 24/Re             # Stokes drag below the table
      table:                   # [Re, Cd] of simulator.js's baseball table
        - [0.2, 120]
        - [0.25178508235883346, 95.319]
        - [0.31697863849222274, 75.715]
        - [0.39905246299377595, 61]
        - [0.502377286301916, 50]
        - [0.632455532033676, 41]
        - [0.7962143411069945, 32.5]
        - [1.0023744672545445, 26]
        - [1.2619146889603867, 21.5]
        - [1.5886564694485632, 17.7]
        - [2.0, 14.4]
        - [2.517850823588335, 12.3]
        - [3.1697863849222268, 10.2]
        - [3.9905246299377595, 8.45]
        - [5.023772863019159, 7]
        - [6.324555320336759, 5.9]
        - [7.962143411069947, 5]
        - [10.023744672545446, 4.28]
        - [12.619146889603867, 3.65]
        - [15.886564694485628, 3.12]
        - [20.0, 2.65]
        - [25.178508235883353, 2.3]
        - [31.697863849222287, 1.96]
        - [39.90524629937758, 1.69]
        - [50.2377286301916, 1.47]
        - [63.24555320336759, 1.28]
        - [79.62143411069947, 1.15]
        - [100.2374467254545, 1]
        - [126.1914688960386, 0.895]
        - [158.86564694485628, 0.82]
        - [200.0, 0.745]
        - [251.7850823588335, 0.68]
        - [316.97863849222284, 0.63]
        - [399.0524629937758, 0.58]
        - [502.377286301916, 0.55]
        - [632.4555320336759, 0.52]
        - [796.2143411069947, 0.49]
        - [1002.374467254545, 0.465]
        - [1261.9146889603862, 0.445]
        - [1588.6564694485628, 0.435]
        - [2000.0, 0.41]
        - [2517.850823588333, 0.4]
        - [3169.7863849222285, 0.39]
        - [3990.5246299377577, 0.387]
        - [5023.772863019165, 0.387]
        - [6324.555320336759, 0.39]
        - [7962.143411069938, 0.393]
        - [10023.74467254545, 0.395]
        - [12619.14688960386, 0.415]
        - [15886.564694485642, 0.44]
        - [20000.0, 0.465]
        - [25178.508235883324, 0.48]
        - [31697.86384922228, 0.486]
        - [39905.246299377584, 0.493]
        - [50237.72863019165, 0.498]
        - [63245.553203367585, 0.505]
        - [79621.4341106994, 0.51]
        - [100237.4467254545, 0.513]
        - [126191.4688960386, 0.516]
        - [158865.64694485645, 0.3]
        - [200000.0, 0.385]
        - [251785.08235883323, 0.375]
        - [316978.6384922229, 0.375]
        - [399052.4629937758, 0.375]
        - [502377.28630191647, 0.376]
        - [632455.5320336759, 0.376]
        - [796214.341106994, 0.376]
        - [1002374.4672545451, 0.377]
        - [1261914.6889603862, 0.377]
        - [1588656.4694485646, 0.377]
        - [2000000.0, 0.377]
        - [2517850.8235883326, 0.378]
        - [3169786.3849222288, 0.378]
        - [3990524.6299377577, 0.378]
        - [5023772.863019165, 0.378]
        - [6324555.320336759, 0.379]
        - [7962143.411069939, 0.379]
        - [10023744.67254545, 0.379]
