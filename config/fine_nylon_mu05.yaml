# The paper's Fig. 18: effect of bending rigidity, nylon at mu = 0.5 in the 90 deg arc.
extends: fine_ss_mu05.yaml
name: fine_nylon_mu05
description: Fine manipulation in the 90 deg arc, nylon, mu = 0.5 (paper Fig. 18)
instrument: {material: nylon}
