description: >
  M2 Floating-Arm Trebuchet, the paper's case: the release time that throws the payload
  farthest at drag K, landing at the payload's starting height.
model: {name: floating_arm}
parameters: {K: 5}
flight: {drag: {law: linear, K: K}}
design:
  variables:
    t_release: {lower: 0.05, upper: 2.0}
  maximize: range
expect:   # an independent sympy derivation integrated by scipy DOP853 (rtol 1e-12), dense release scan + polish
  - set: {K: 0}    # 293.591 at t = 1.10599 is the other peak
    t_release: {value: 1.14507438224, rtol: 1e-6, source: independent sympy + DOP853 scan and polish}
    range: {value: 301.714089673, rtol: 1e-8, source: independent sympy + DOP853 scan and polish}
  - set: {K: 5}
    t_release: {value: 1.14662006522, rtol: 1e-6, source: independent sympy + DOP853 scan and polish}
    range: {value: 219.225360841, rtol: 1e-8, source: independent sympy + DOP853 scan and polish}
  - set: {K: 10}   # the order of the peaks flips: 169.372 at t = 1.15178 is the other
    t_release: {value: 1.11873617026, rtol: 1e-6, source: independent sympy + DOP853 scan and polish}
    range: {value: 169.716028643, rtol: 1e-8, source: independent sympy + DOP853 scan and polish}
