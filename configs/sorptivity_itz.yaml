# Sorptivity of the itz specimen, T9 (S: 0.276, a prediction): the sorptivity stage of capillary_itz.yaml
# (capillary.sorptivity_test) as a case of its own, so that configs/paper.yaml runs it in a worker
# beside the capillary test. Dry specimen (gas at 0.1 MPa), liquid at 0.14 MPa along the bottom, gas
# at 0.10 MPa on the top (gas escapes), sides sealed, 90 s. The specimen, network, fluid and flow of
# capillary_itz.yaml, with the stage's flow.dt_max (capillary.sorptivity_dt_max, 1 s): the stage
# field for field (tests/workflows/test_suite_split.py), so the same steps and the same S.
name: sorptivity_itz
test: sorptivity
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
  depth_rule: mean_radius     # t_z = mean mortar radius, as the uniaxial configs
  bond_range: 1.1             # as the uniaxial configs (the DEM calibration)
  aggregate_strength_ratio: 0.75  # as the uniaxial configs: the aggregate-mortar interface
  itz_strength_ratio: 2.19    # as the uniaxial configs: ITZ-ITZ bonds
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
  dt_max: 1.0                 # the stage's flow.dt_max (capillary.sorptivity_dt_max)
  pc_prefactor: 0.50          # calibrated: S(mortar) = 0.405 mm/min^0.5 (T7)
  capillary_law: slit         # P_c = 2 sigma cos(theta) / h, the meniscus between the channel's plates
sorptivity:
  initial_saturation: 0.0
  inlet_pressure: 1.4e5
  outlet_pressure: 1.0e5
  duration: 90.0
  samples: 60
  map_times: [90.0]
output:
  figures: true
