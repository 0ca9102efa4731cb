# Uniaxial compression of a graded concrete at real size, 100 x 100 mm: Fuller-graded aggregates
# (2-16 mm, 45 % of the area) as rigid clumps, each in an ITZ band of 3 layers of d = 0.25 mm discs at
# 20 %, in mortar of the paper's discs at 5 % (docs/model.md §2); 82,463 discs (seed 1), for a GPU.
# The DEM constants are the paper's and the calibration choices of uniaxial_itz.yaml
# (docs/validation.md, "DEM calibration"):
#   - dense 5 % packing by overlaps, bonds with their rest overlap (stress-free start), a broken
#     bond keeps its rest overlap;
#   - bonds also between near-contacts, closer than 1.1 (R_a + R_b) at t = 0 (bond_range);
#   - stress depth t_z = mean radius of the mortar spheres (depth_rule).
name: concrete_100mm_uniaxial
test: uniaxial
device: cuda:0
precision: float64
specimen:
  kind: concrete
  seed: 1
  width: 0.1
  height: 0.1
  porosity: 0.05              # mortar (the paper's)
  d_min: 0.25e-3              # mortar discs (the paper's)
  d_max: 0.75e-3
  itz_layers: 3               # ITZ: 3 layers of 0.25 mm discs at 20 % (the paper's)
  itz_d: 0.25e-3
  itz_porosity: 0.20
  grading: {curve: fuller, exponent: 0.5, d_min: 2.0e-3, d_max: 16.0e-3, fraction: 0.45}
dem:
  aggregate_strength_ratio: 0.75  # as the uniaxial configs: the aggregate-mortar interface
  itz_strength_ratio: 2.19    # as the uniaxial configs: ITZ-ITZ bonds (mean mortar radius / ITZ radius)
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
  bond_range: 1.1             # bonds at t = 0 between pairs closer than 1.1 (R_a + R_b): YADE's interaction detection factor at bond creation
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
