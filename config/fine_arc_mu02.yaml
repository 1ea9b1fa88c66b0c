# The paper's Figs. 15, 16: after full insertion into the 90 deg arc, fine manipulation with a
# sine x = A sin(2 pi f t), A = 10 mm, f = 1 Hz, mu = 0.2.
extends: insertion_arc_mu0.yaml
name: fine_arc_mu02
description: Fine manipulation in the 90 deg arc, mu = 0.2 (paper Figs. 15, 16)
friction: {mu: 0.2}
drive:
  profile:
    - insertion: {distance_m: 1.0, speed_m_s: 0.010, accel_m_s2: 0.010}
    - hold: {duration_s: 1.0}
    - sine: {amplitude_m: 0.010, frequency_hz: 1.0, cycles: 3}
output:
  every_n_steps: 2              # 2 ms: the stick-slip velocities need it
