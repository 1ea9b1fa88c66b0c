# The paper's Fig. 13: the same insertion into the 90 deg arc with friction mu = 0.5.
extends: insertion_arc_mu0.yaml
name: insertion_arc_mu05
description: Insertion into the 90 deg arc, mu = 0.5 (paper Fig. 13)
friction: {mu: 0.5}
