description: >
  M1 (vehicle as counterweight), the paper's test case: the release time that throws the
  container farthest forward at drag K, landing on the ground y = -l2.
model: {name: vehicle_trebuchet, preset: paper}
parameters: {K: 5}
flight: {drag: {law: linear, K: K}}
design:
  variables:
    t_release: {lower: 0.05, upper: 2.0}
  maximize: range
expect:   # an independent sympy derivation integrated by scipy DOP853 (rtol 1e-12), dense release scan + polish
  - set: {K: 0}
    t_release: {value: 0.869017283533, rtol: 1e-6, source: independent sympy + DOP853 scan and polish}
    range: {value: 161.559043134, rtol: 1e-8, source: independent sympy + DOP853 scan and polish}
  - set: {K: 5}
    t_release: {value: 0.883087264224, rtol: 1e-6, source: independent sympy + DOP853 scan and polish}
    range: {value: 119.934457933, rtol: 1e-8, source: independent sympy + DOP853 scan and polish}
  - set: {K: 10}   # the late peak wins at K = 10 (97.699 at t = 0.8891 is the other)
    t_release: {value: 0.959569634116, rtol: 1e-6, source: independent sympy + DOP853 scan and polish}
    range: {value: 98.0163728162, rtol: 1e-8, source: independent sympy + DOP853 scan and polish}
