# Sorptivity of the aggregate specimen, T8 (S: 0.401, a prediction): the sorptivity stage of capillary_aggregate.yaml
# (capillary.sorptivity_test) as a case of its own, so that configs/paper.yaml runs it in a worker
# beside the capillary test. Dry specimen (gas at 0.1 MPa), liquid at 0.14 MPa along the bottom, gas
# at 0.10 MPa on the top (gas escapes), sides sealed, 90 s. The specimen, network, fluid and flow of
# capillary_aggregate.yaml, with the stage's flow.dt_max (capillary.sorptivity_dt_max, 1 s): the stage
# field for field (tests/test_suite_split.py), so the same steps and the same S.
name: sorptivity_aggregate
test: sorptivity
device: cpu
precision: float64
specimen:
  kind: aggregate
  seed: 1
  porosity: 0.05
  n_spheres: 400
  d_min: 0.25e-3
  d_max: 0.75e-3
dem:
  depth_rule: mean_radius     # t_z = mean mortar radius, as the uniaxial configs
  bond_range: 1.1             # as the uniaxial configs (the DEM calibration)
  dt: null
network:
  ch: 1.0
  h_inf: 4.5e-8
  h0: 1.4256e-6               # calibrated on kappa(mortar) = 4e-16 m^2 (T6)
  sigma_mode: rest            # sigma_e from the DEM contact forces (stress-free bonds at rest)
  v_min_fraction: 0.1
  itz_contact_gap: 1.0e-6     # ITZ near-contacts (gaps < 1 um) are contacts, as in permeability_p20.yaml (no effect without ITZ discs)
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
  pc_prefactor: 0.187         # calibrated on the mortar sorptivity (T7)
sorptivity:
  initial_saturation: 0.0
  inlet_pressure: 1.4e5
  outlet_pressure: 1.0e5
  duration: 90.0
  samples: 60
  map_times: [90.0]
output:
  figures: true
