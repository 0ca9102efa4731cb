# Uniaxial compression of the mortar specimen (paper Fig. 1a; TARGETS T1-T3).
name: uniaxial_mortar
test: uniaxial
device: cpu
precision: float64
specimen:
  kind: mortar
  seed: 1
  porosity: 0.05
dem:
  young_modulus: 16.8e9
  stiffness_ratio: 0.20
  cohesion: 180.0e6
  tensile_strength: 28.0e6
  friction_angle_deg: 18.0
  density: 2600.0
  damping: 0.20
  dt: null          # auto: 0.5 x the worst-case stability bound (the paper used 5e-8; it goes unstable when a crushed specimen packs small spheres)
  dt_safety: 0.5
uniaxial:
  strain_rate: 1.0
  max_strain: 0.02
  record_every: 200
