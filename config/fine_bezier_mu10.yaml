# The paper's Fig. 17: fine manipulation in the Bezier tube, mu = 1.0.
extends: fine_bezier_mu02.yaml
name: fine_bezier_mu10
description: Fine manipulation in the Bezier tube, mu = 1.0 (paper Fig. 17)
friction: {mu: 1.0}
