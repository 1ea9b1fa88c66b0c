# The paper's insertion study (Khatait et al. 2011, Figs. 7, 8, 12): a stainless-steel wire of
# 0.5 mm, 1000 mm long, 10 elements, pushed into a tube whose centre line is a straight entry,
# a 90 deg arc of radius 500 mm and a straight exit; no friction.
name: insertion_arc_mu0
description: Insertion into the 90 deg arc, mu = 0 (paper Figs. 7, 8, 12)

instrument:
  length_m: 1.0
  elements: 10
  material: stainless_steel     # Table 1; EA, EI, rho A, rho I follow for a round wire (Table 2)
  diameter_m: 0.0005
  material_damping_s: 1.0e-4    # choice: deformation-rate damping s_d = c S de/dt (MODEL.md §2)

tube:
  inner_diameter_m: 0.004       # Da: contact begins at offset a = Da/2 (MODEL.md §4 choice)
  outer_diameter_m: 0.005       # Db: full contact beyond offset b = Db/2
  segments:
    - line: {length_m: 0.1}     # choice: the paper does not give the straight parts' lengths
    - arc: {radius_m: 0.5, angle_deg: -90}   # turning right, toward -Y (paper Fig. 7)
    - line: {length_m: 0.3}

contact:
  stiffness_n_m: 1.0e6          # choice: the paper gives no k; value of a published reuse
  damping_n_s_m: 10.0           # choice: likewise for c_w

friction:
  model: coulomb
  mu: 0.0
  regularisation_s_m: 1.0e3     # choice: c_v, a tanh transition of about +-1 mm/s (at 1e4 Newton
                                # failed in stick-slip at mu = 1)

drive:
  profile:
    # 0.010 m/s^2 to 0.010 m/s, cruise, 0.010 m/s^2 to rest: the whole 1 m inside (101 s)
    - insertion: {distance_m: 1.0, speed_m_s: 0.010, accel_m_s2: 0.010}
  max_speed_m_s: 0.1
  max_accel_m_s2: 1.0

solver:
  time_step_s: 0.001
  spectral_radius: 0.0          # generalised-alpha rho_inf: 0 damps the stiff wall and axial modes
                                # most; at 0.5 a frictionless wire rattling between the walls
                                # gained energy until the step failed (dt = 1 ms)

output:
  every_n_steps: 10             # record every 10 ms of simulated time
