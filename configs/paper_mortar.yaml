# The fast mortar subset of configs/paper.yaml (about 70 s on one CPU core): uniaxial
# compression, permeability, and the capillary flow test with its Hall sorptivity, one report.
suite: paper_mortar
cases:
  - config: uniaxial_mortar.yaml
  - config: permeability_p05.yaml
  - config: capillary_mortar.yaml
