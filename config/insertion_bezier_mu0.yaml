# The paper's Figs. 9, 10, 11, 14: insertion into a tube with two Bezier bends, mu = 0.
# The paper does not give the control points (choice): a right turn from +X to -Y, a short
# straight, a left turn back to +X, with straight parts at both ends. Smallest radius of
# curvature 0.137 m (the tube is refused at load time if it were below b = 2.5 mm).
extends: insertion_arc_mu0.yaml
name: insertion_bezier_mu0
description: Insertion into the two-bend Bezier tube, mu = 0 (paper Figs. 9, 10, 11, 14)
tube:
  segments:
    - line: {length_m: 0.1}
    - bezier: {control_points_m: [[0.1, 0.0], [0.18, 0.0], [0.25, -0.07], [0.25, -0.15]]}
    - line: {length_m: 0.1}
    - bezier: {control_points_m: [[0.25, -0.25], [0.25, -0.33], [0.32, -0.4], [0.4, -0.4]]}
    - line: {length_m: 0.6}
