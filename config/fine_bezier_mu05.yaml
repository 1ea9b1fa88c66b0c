# The paper's Fig. 17: fine manipulation in the Bezier tube, mu = 0.5.
extends: fine_bezier_mu02.yaml
name: fine_bezier_mu05
description: Fine manipulation in the Bezier tube, mu = 0.5 (paper Fig. 17)
friction: {mu: 0.5}
