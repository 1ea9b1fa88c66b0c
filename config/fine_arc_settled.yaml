# Fine manipulation alone (the sine of Figs. 15, 16 without the 101 s insertion before it): the
# wire starts fully inserted into the 90 deg arc, settled on the centre line, and follows two
# cycles of x = A sin(2 pi f t), A = 10 mm, f = 1 Hz; mu = 0.2. A run takes about a second: the
# base of the identification example (doc/identification.md).
extends: fine_arc_mu02.yaml
name: fine_arc_settled
description: Two cycles of fine manipulation in the 90 deg arc, starting settled and fully inserted, mu = 0.2
initial: {shape: centre_line, insertion_m: 1.0}
drive:
  profile:
    - sine: {amplitude_m: 0.010, frequency_hz: 1.0, cycles: 2}
