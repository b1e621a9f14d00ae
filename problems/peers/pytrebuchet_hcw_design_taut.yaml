description: >
  pytrebuchet's design problem (see pytrebuchet_hcw_design.yaml) with its constrained
  variant: the sling stays taut through the sling phase. Here the tension is the physical
  one, the force in the sling from the projectile's equation of motion with gravity,
  T = -m (a - g) . u (u the unit vector from the arm's tip to the projectile), held >= 0 at
  every mesh point of the sling phase and checked densely in the verification.
  pytrebuchet's own check, -(a . d) > 0 with d the unnormalised tip-to-projectile vector,
  leaves gravity out: it is not a force, and it admits slings that would have to push.
units: SI
model:
  name: hinged_counterweight
  params: {l1: (1 - f)*L, l2: f*L, ma: arm_mass, Ia: arm_mass*L^2/12, la: (2*f - 1)*L/2,
           m1: 98.09, l4: 2.0, h: 5.0, m2: 4.0, Iw: 0}
parameters:
  L: 8.542
  arm_mass: 10
  rho: 1.225
  nu: 1.47e-5
  diameter: 0.35
flight:
  drag: {Cd: clift_grace_weber(Re), diameter: diameter, density: rho, viscosity: nu}
design:
  variables:
    f: {lower: 0.5, upper: 0.9, guess: 0.795}
    l3: {lower: 1, upper: 10, guess: 6.833}
    release_angle: {lower: 25*pi/180, upper: 60*pi/180, guess: 45*pi/180}
  maximize: range
  subject_to:
    - {path: sling_tension >= 0, over: sling}
expect:   # the independent global search of pytrebuchet_hcw_design.yaml with the physical tension
          # >= 0 (Nelder-Mead with a penalty, then SLSQP on the tension, DOP853 1e-11/1e-12):
          # 150.83557 at f 0.677765, l3 5.6071, 41.19 deg, the constraint active in the whip
          # (t = 1.358 s, release 1.530 s); the optimum is flat along the constraint (+-1e-5 m).
          # pytrebuchet's SLSQP on its own criterion stops at 150.4580 (f 0.67816, l3 5.52567)
  range: {value: 150.83557, rtol: 2e-7, source: "independent search: 150.8355632 (Nelder-Mead) and 150.8355698 (SLSQP)"}
  f: {value: 0.677765, rtol: 1e-5, source: "independent search: 0.6777641 and 0.6777648"}
  l3: {value: 5.6071, rtol: 1e-4, source: "independent search: 5.606932 and 5.607172"}
  release_angle: {value: 0.71890, rtol: 2e-4, source: "independent search: 41.1853 and 41.1909 degrees"}
