# Capillary flow test of a graded concrete at real size, 100 x 100 mm (the specimen of
# concrete_100mm_uniaxial.yaml; paper section 5, Fig. 4, at 10 x the paper's side). Every VP at 0.1 MPa
# with 97 % liquid, liquid at 0.14 MPa along the bottom, every other face sealed, 293.16 K, 90 s.
# The calibration (ch from T6, the layer geometry from T4) is that of capillary_itz.yaml, left
# unchanged: the aggregates are sealed barriers, the ITZ channels take network.itz_ch. Hall's
# sorptivity S comes from the sorptivity stage on the same specimen (capillary.sorptivity_test).
# About 1e5 VPs: the implicit flow's Newton runs on the device (CPR + BiCGSTAB). Every value is SI.
name: concrete_100mm_capillary
test: capillary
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
fluid:
  surface_tension: 0.0728
  contact_angle_deg: 0.0
flow:
  scheme: implicit
  ds_max: 0.2
  dt_max: 0.1                 # studies/tradeoff: dt_max 1 s puts the time to full saturation 27 % late
  pc_prefactor: 0.50          # calibrated: S(mortar) = 0.405 mm/min^0.5 (T7)
  capillary_law: slit         # P_c = 2 sigma cos(theta) / h, the meniscus between the channel's plates
  linear_solver: auto         # iterative (device Newton, BiCGSTAB) from 20000 VPs, else direct
  preconditioner: cpr         # pressure AMG + block Gauss-Seidel: a quarter of amg's BiCGSTAB iterations at the 100 mm front (docs/performance.md)
sorptivity:                   # Hall's sorptivity stage: dry start, gas vented at the top
  initial_saturation: 0.0
  inlet_pressure: 1.4e5
  outlet_pressure: 1.0e5
  duration: 90.0
  samples: 60
  map_times: [90.0]
capillary:
  initial_pressure: 1.0e5
  initial_saturation: 0.97
  inlet_pressure: 1.4e5
  inlet_side: bottom
  duration: 90.0
  samples: 40
  map_times: [1.0, 10.0, 90.0]
  sorptivity_test: true
mechanics:
  mode: none                  # rigid skeleton (the pressures move the stiff bonded skeleton by ~1e-8 m: docs/validation.md, docs/numerics.md §6)
load:
  stress: 0.0
output:
  figures: true
  vtk: true
