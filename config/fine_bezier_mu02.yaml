# The paper's Fig. 17: fine manipulation in the Bezier tube, mu = 0.2 (also 0.5 and 1.0).
extends: insertion_bezier_mu0.yaml
name: fine_bezier_mu02
description: Fine manipulation in the Bezier tube, mu = 0.2 (paper Fig. 17)
friction: {mu: 0.2}
drive:
  profile:
    - insertion: {distance_m: 1.0, speed_m_s: 0.010, accel_m_s2: 0.010}
    - hold: {duration_s: 1.0}
    - sine: {amplitude_m: 0.010, frequency_hz: 1.0, cycles: 3}
output:
  every_n_steps: 2
