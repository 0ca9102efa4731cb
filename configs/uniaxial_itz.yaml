# Uniaxial compression of the mortar + aggregate + ITZ of d = 0.25 mm spheres at p = 20 % (paper Fig. 1c).
# T1-T3. Every value is SI. Calibration choices (docs/validation.md, "DEM calibration"):
#   - dense 5 % packing by overlaps (coordination ~5.2, mean overlap ~0.16 R), bonds with their
#     rest overlap (stress-free start), a broken bond keeps its rest overlap;
#   - bonds also between near-contacts, closer than 1.1 (R_a + R_b) at t = 0 (bond_range);
#   - stress depth t_z = mean radius of the mortar spheres (depth_rule): with t_z = mean diameter
#     every stress is half as large;
#   - the aggregate-mortar interface at 0.75 x the mortar's T_c and C_c, the ITZ-ITZ bonds at
#     2.19 x (aggregate_strength_ratio, itz_strength_ratio; a pair takes the min of its two discs').
#   Seeds 1-10 (mean +- std): mortar 65.6 +- 5.8, + aggregate 68.8 +- 7.3, + ITZ 54.3 +- 3.1 MPa (paper 52-62).
name: uniaxial_itz
test: uniaxial
device: cpu
precision: float64
specimen:
  kind: itz
  seed: 1
  porosity: 0.05
  n_spheres: 400
  d_min: 0.25e-3
  d_max: 0.75e-3
dem:
  young_modulus: 16.8e9       # E_c (paper)
  stiffness_ratio: 0.20       # nu_c (paper)
  cohesion: 180.0e6           # C_c (paper)
  tensile_strength: 28.0e6    # T_c (paper)
  friction_angle_deg: 18.0    # mu (paper)
  density: 2600.0             # rho (paper)
  damping: 0.20               # alpha_d (paper)
  dt: null                    # 0.5 x the worst-case stability bound (~3e-8 s); the paper's 5e-8 goes unstable in a collapse
  dt_safety: 0.5
  depth: null
  depth_rule: mean_radius     # t_z (docs/validation.md: sensitivity of the peak to it)
  bond_range: 1.1             # bonds at t = 0 between pairs closer than 1.1 (R_a + R_b); 1.0 leaves the loose ITZ at 43 MPa (docs/validation.md)
  aggregate_strength_ratio: 0.75  # T_c, C_c of the aggregate-mortar interface / the mortar's (calibrated: it is the weaker link)
  itz_strength_ratio: 2.19    # ITZ-ITZ bonds: mean mortar radius / ITZ radius, undoing T_c R^2's size effect at a fixed t_z
  contact_moments: false
  rest_overlap_memory: true
uniaxial:
  strain_rate: 1.0            # 1/s; halving it changes the 5-seed mean peak by < 5 % (docs/validation.md)
  max_strain: 0.02
  stop_post_peak: 0.5
  record_every: 200
  snapshots: 8
output:
  figures: true
  vtk: false
