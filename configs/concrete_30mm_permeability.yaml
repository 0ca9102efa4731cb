# Darcy permeability of a graded concrete, 30 x 30 mm: Fuller-graded aggregates (2-4 mm, 45 % of the
# area) sealed as barriers, each in an ITZ band of 3 layers of d = 0.25 mm discs at 20 %, in mortar of
# the paper's discs at 5 % (docs/model.md §2). The network is that of the 100 mm concrete configs
# (concrete_100mm_*.yaml): ch = 2.5946 (kappa of the mortar = 4e-16 m^2, T6), itz_ch = 2.8855 (kappa
# of the p = 20 % packing = 4e-15 m^2, T6). Saturated; liquid at 4.0 MPa on the bottom, 1.0 MPa on
# the top, sides sealed (the pressures of permeability_p05.yaml). docs/validation.md compares kappa
# with the effective-medium estimate from the mortar's and the ITZ's kappa (tests/specimen/test_concrete_permeability.py).
name: concrete_30mm_permeability
test: permeability
device: cpu
precision: float64
specimen:
  kind: concrete
  seed: 1
  width: 0.03
  height: 0.03
  porosity: 0.05              # mortar (the paper's)
  d_min: 0.25e-3              # mortar discs (the paper's)
  d_max: 0.75e-3
  itz_layers: 3               # ITZ: 3 layers of 0.25 mm discs at 20 % (the paper's)
  itz_d: 0.25e-3
  itz_porosity: 0.20
  grading: {curve: fuller, exponent: 0.5, d_min: 2.0e-3, d_max: 4.0e-3, fraction: 0.45}
dem:
  aggregate_strength_ratio: 0.75  # as the uniaxial configs: the aggregate-mortar interface
  itz_strength_ratio: 2.19    # as the uniaxial configs: ITZ-ITZ bonds (mean mortar radius / ITZ radius)
  depth_rule: mean_radius     # t_z = mean mortar radius, as the uniaxial configs (kappa does not depend on it)
network:
  ch: 2.5946                  # calibrated: kappa(mortar) = 4e-16 m^2 (T6)
  itz_ch: 2.8855              # calibrated: kappa(p = 20 %) = 4e-15 m^2, the ITZ's (T6)
  h_inf: 4.5e-8
  h0: 3.25e-6                 # the paper's zero-stress aperture
  hydraulic_geometry: layer   # the discs read as a layer of spheres (docs/model.md, N8)
  hydraulic_offset: 80.0e-6   # calibrated with virtual_overlap on kappa(p = 5 %) at ch = 1 and 20 (T4)
  virtual_overlap: 68.0e-6    # contacts overlapping this much stay closed (virtual channels)
  sigma_mode: rest            # sigma_e from the DEM contact forces (stress-free bonds at rest)
  v_min_fraction: 0.1
  aggregate: sealed           # the aggregate's discs are a barrier: no channel between them (network.py N6)
permeability:
  inlet_pressure: 4.0e6
  outlet_pressure: 1.0e6
  chosen_ch: 2.5946
flow:
  scheme: implicit
  linear_solver: auto
output:
  figures: false
