# The first 30 s of the paper's fine-manipulation case in the 90 deg arc (the tip is 0.19 m into
# the tube, past the start of the bend): friction coefficient and wire material swept, 9 cases.
#   flex-instrument-sim sweep fine_arc_mu_material --out out/sweep
base: fine_arc_mu02
until_s: 30.0
grid:
  friction.mu: [0.1, 0.2, 0.5]
  instrument.material: [stainless_steel, kevlar, nylon]
