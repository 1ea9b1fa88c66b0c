# The paper's Fig. 18: effect of bending rigidity, kevlar at mu = 0.5 in the 90 deg arc.
extends: fine_ss_mu05.yaml
name: fine_kevlar_mu05
description: Fine manipulation in the 90 deg arc, kevlar, mu = 0.5 (paper Fig. 18)
instrument: {material: kevlar}
