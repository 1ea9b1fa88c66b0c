# The paper's Fig. 18: effect of bending rigidity, stainless steel at mu = 0.5. The paper does not
# say which tube (choice): the 90 deg arc, where the backlash bound 2 a theta of MODEL.md §8 holds.
extends: fine_arc_mu02.yaml
name: fine_ss_mu05
description: Fine manipulation in the 90 deg arc, stainless steel, mu = 0.5 (paper Fig. 18)
friction: {mu: 0.5}
