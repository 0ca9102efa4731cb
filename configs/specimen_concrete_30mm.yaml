# A graded concrete meso-structure, 30 x 30 mm: Fuller-graded aggregates (2-8 mm, 45 % of the
# area) with ITZ bands, in mortar of the paper's discs at 5 % porosity (docs/model.md §2).
#   python -m dempore_warp specimen configs/specimen_concrete_30mm.yaml --out concrete30.csv
name: specimen_concrete_30mm
test: uniaxial
device: cpu
specimen:
  kind: concrete
  seed: 1
  width: 0.03
  height: 0.03
  porosity: 0.05
  grading: {curve: fuller, exponent: 0.5, d_min: 2.0e-3, d_max: 8.0e-3, fraction: 0.45}
