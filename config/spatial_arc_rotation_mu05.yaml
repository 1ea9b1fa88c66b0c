# The spatial model (issue 11): the paper's 90 deg arc turned to bend toward +Z (plane_deg 90),
# mu = 0.5; the wire is pushed fully in, rests, then the drive rolls it +-90 deg about its axis
# (a rotation sine): the tip's roll against the input roll shows the rotational hysteresis.
name: spatial_arc_rotation_mu05
description: Rotation sine in the 90 deg arc bent toward +Z, mu = 0.5 (spatial model)
extends: insertion_arc_mu0.yaml

instrument:
  model: spatial
  poisson_ratio: 0.3            # G = E / (2 (1 + nu)): GJ = EI / (1 + nu) for the round wire

tube:
  segments:
    - line: {length_m: 0.1}
    - arc: {radius_m: 0.5, angle_deg: 90, plane_deg: 90}   # bends from +X up to +Z
    - line: {length_m: 0.3}

friction:
  mu: 0.5

drive:
  profile:
    - insertion: {distance_m: 1.0, speed_m_s: 0.010, accel_m_s2: 0.010}
    - hold: {duration_s: 1.0}
    - rotation_sine: {amplitude_deg: 90, frequency_hz: 0.5, cycles: 2}
  max_rotation_speed_deg_s: 360
  max_torque_nm: 0.01
