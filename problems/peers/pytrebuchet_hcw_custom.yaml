description: >
  pytrebuchet's hinged-counterweight test case (the machine of pytrebuchet_hcw.yaml) declared
  entirely in this file, without the built-in model: its points and masses, the arm's and the
  counterweight's inertia as extra kinetic energy, the ground phase with the projectile held
  on y = 0 by a Lagrange multiplier until the normal force falls through zero, the sling
  phase, release when the velocity angle falls through release_angle. It must throw exactly
  as the built-in hinged_counterweight does (a test checks it). SI units.
units: SI
model:
  custom:
    name: hcw_in_a_file
    coordinates: [u, v, w]          # lever from the vertical, hanger and sling relative to it
    parameters: {l1: 1.75, l2: 6.8, l3: 6.83, l4: 2.0, h: 5.0, m1: 100.0, m2: 4.0, ma: 10.7, Ia: 65.0,
                 la: 2.52, Iw: 0.0}
    points:
      counterweight: {x: -l1*sin(u) + l4*sin(u + v), y: h + l1*cos(u) - l4*cos(u + v), mass: m1}
      projectile: {x: l2*sin(u) - l3*sin(u - w), y: h - l2*cos(u) + l3*cos(u - w), mass: m2}
      arm: {x: la*sin(u), y: h - la*cos(u), mass: ma}
    markers:
      pivot: {x: 0, y: h}
      short_end: {x: -l1*sin(u), y: h + l1*cos(u)}
      arm_tip: {x: l2*sin(u), y: h - l2*cos(u)}
    kinetic: 0.5*Ia*Du^2 + 0.5*Iw*(Du + Dv)^2
    # at rest: the arm's tip on the ground, the weight hanging, the sling flat on the ground
    initial: {u: asin(h/l2) - pi/2, v: pi/2 - asin(h/l2), w: asin(h/l2)}
    payload: projectile
    ground: 0
    range_from: origin
    links: [[short_end, arm_tip], [short_end, counterweight], [arm_tip, projectile]]
    phases:
      - name: ground
        contacts: {normal_force: {point: projectile, curve: y}}
        forces: {sling_tension: {tension: {point: projectile, anchor: arm_tip}}}
        end: {event: normal_force, direction: falling, name: lift_off}
      - name: sling
        forces: {sling_tension: {tension: {point: projectile, anchor: arm_tip}}}
    release: angle
parameters:
  release_angle: 45*pi/180
  rho: 1.225
  nu: 1.47e-5
  diameter: 0.35
flight:
  drag: {Cd: clift_grace_weber(Re), diameter: diameter, density: rho, viscosity: nu}
