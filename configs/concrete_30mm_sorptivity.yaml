# Sorptivity of a graded concrete, 30 x 30 mm (17,332 VPs): the reduced variant of
# concrete_100mm_sorptivity.yaml, Fuller-graded aggregates 2-8 mm at 45 % of the area (the grading of
# specimen_concrete_30mm.yaml), the same network, fluid and flow constants (those of
# sorptivity_itz.yaml). Dry specimen, liquid at 0.14 MPa along the bottom, gas vented on the top.
# 120 s: S from the early uptake (measured at 2 s: front 3.0 mm, i = 0.224 mm, S = 1.21 mm/min^0.5).
# On one CPU core a step takes about 2 s, so the 120 s take hours there; --set
# sorptivity.duration=2.0 runs in about 7 min (docs/performance.md).
name: concrete_30mm_sorptivity
test: sorptivity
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
  grading: {curve: fuller, exponent: 0.5, d_min: 2.0e-3, d_max: 8.0e-3, fraction: 0.45}
dem:
  aggregate_strength_ratio: 0.75  # as the uniaxial configs: the aggregate-mortar interface
  itz_strength_ratio: 2.19    # as the uniaxial configs: ITZ-ITZ bonds (mean mortar radius / ITZ radius)
  depth_rule: mean_radius     # t_z = mean mortar radius, as the uniaxial configs
  bond_range: 1.1             # as the uniaxial configs (the DEM calibration)
  dt: null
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
  inlet_side: bottom          # the stage's: the capillary test's inlet, vented on the opposite face
  outlet_side: top
fluid:
  surface_tension: 0.0728
  contact_angle_deg: 0.0
flow:
  scheme: implicit
  ds_max: 0.2
  dt_max: 1.0                 # as sorptivity_itz.yaml (the capillary stage's capillary.sorptivity_dt_max)
  pc_prefactor: 0.50          # calibrated: S(mortar) = 0.405 mm/min^0.5 (T7)
  capillary_law: slit         # P_c = 2 sigma cos(theta) / h, the meniscus between the channel's plates
  linear_solver: auto         # iterative (device Newton, BiCGSTAB) from 20000 VPs, else direct
  preconditioner: cpr         # pressure AMG + block Gauss-Seidel: half amg's BiCGSTAB iterations at the front (docs/numerics.md §4)
sorptivity:
  initial_saturation: 0.0
  inlet_pressure: 1.4e5
  outlet_pressure: 1.0e5
  duration: 120.0
  samples: 60
  map_times: [120.0]
mechanics:
  mode: none                  # rigid skeleton: no load is applied
output:
  figures: true
