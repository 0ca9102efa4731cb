# The paper's cases in order, and one report (runs/paper/report.md): DEM calibration (uniaxial,
# T1-T3), permeability (T4-T6), sorptivity (T7), the three capillary flow tests (T8-T11) and the
# scenes of its conclusions (T12-T14). Every number lands in the report next to the paper's.
# python -m dempore_warp run configs/paper.yaml [--set device=cuda:0] [--out DIR]
suite: paper
cases:
  - config: uniaxial_mortar.yaml
    seeds: 1-10                 # T1/T2 on the mean of seeds 1-10 (one batched model), besides seed 1's run
  - config: uniaxial_aggregate.yaml
    seeds: 1-10
  - config: uniaxial_itz.yaml
    seeds: 1-10
  - config: permeability_p05.yaml
  - config: permeability_p20.yaml
  - config: sorptivity_mortar.yaml
  - config: sorptivity_aggregate.yaml   # the sorptivity stage of capillary_aggregate.yaml, in a worker of its own
  - config: sorptivity_itz.yaml         # that of capillary_itz.yaml (the longest job of the report)
  - config: capillary_mortar.yaml
    set: {capillary.sorptivity_test: false}   # the sorptivity cases above are their Hall sorptivities
  - config: capillary_aggregate.yaml
    set: {capillary.sorptivity_test: false}
  - config: capillary_itz.yaml
    set: {capillary.sorptivity_test: false}
scenes:
  - name: pressure_direction
    target: T12
    paper: "horizontal fastest, vertical slowest (more absorbed in the same time)"
    description: "Water on the bottom face (vertical flow) or on the left face (horizontal flow) of the mortar, under a vertical plate load of 10 MPa held during the flow (it sets the virtual-channel apertures through the contact forces), and without load (the baseline: how much two faces of one random packing differ)."
    config: capillary_mortar.yaml
    set: {capillary.sorptivity_test: false, capillary.duration: 30.0, capillary.samples: 40, capillary.map_times: [30.0], load.stress: 10.0e6, output.vtk: false}
    plot: absorbed_m
    expect: {metric: absorbed_final_mm, increasing: [vertical, horizontal]}
    variants:
      - {label: vertical, set: {capillary.inlet_side: bottom}}
      - {label: horizontal, set: {capillary.inlet_side: left}}
      - {label: vertical no load, set: {capillary.inlet_side: bottom, load.stress: 0.0}}
      - {label: horizontal no load, set: {capillary.inlet_side: left, load.stress: 0.0}}
  - name: gas_content
    target: T13
    paper: "more initial gas, longer to full saturation"
    description: "Initial gas content 3, 10 and 30 % of the pore volume in the mortar capillary test. The metric is the time to replace half the initial gas volume by liquid (time_to_gas_replaced_s): gas pressed above the inlet's entry pressure leaves through the inlet face, so the uptake creeps on and full saturation is not reached in 60 s."
    config: capillary_mortar.yaml
    set: {capillary.sorptivity_test: false, capillary.duration: 60.0, capillary.samples: 30, capillary.map_times: [60.0], output.vtk: false}
    plot: absorbed_m
    expect: {metric: time_to_gas_replaced_s, increasing: [3 % gas, 10 % gas, 30 % gas]}
    variants:
      - {label: 3 % gas, set: {capillary.initial_saturation: 0.97}}
      - {label: 10 % gas, set: {capillary.initial_saturation: 0.90}}
      - {label: 30 % gas, set: {capillary.initial_saturation: 0.70}}
  - name: inlet_high
    target: T14
    paper: "high pressure: ITZ speeds saturation"
    description: "Inlet water at 4 MPa (hydraulic-dominated): mortar against mortar + aggregate + ITZ."
    config: capillary_mortar.yaml
    set: {capillary.sorptivity_test: false, capillary.duration: 4.0, capillary.samples: 60, capillary.map_times: [4.0], capillary.inlet_pressure: 4.0e6, output.vtk: false}
    plot: saturated_fraction
    expect: {metric: time_to_full_saturation_s, increasing: [ITZ, mortar]}
    variants:
      - {label: mortar, set: {specimen.kind: mortar}}
      - {label: ITZ, set: {specimen.kind: itz}}
  - name: inlet_low
    target: T14
    paper: "low pressure: ITZ slows saturation"
    description: "Inlet water at 0.14 MPa (capillary-dominated): mortar against mortar + aggregate + ITZ. The metric is the time to replace half the initial gas volume by liquid (time_to_gas_replaced_s), as in the gas content scene."
    config: capillary_mortar.yaml
    set: {capillary.sorptivity_test: false, capillary.duration: 60.0, capillary.samples: 30, capillary.map_times: [60.0], output.vtk: false}
    plot: saturated_fraction
    expect: {metric: time_to_gas_replaced_s, increasing: [mortar, ITZ]}
    variants:
      - {label: mortar, set: {specimen.kind: mortar}}
      - {label: ITZ, set: {specimen.kind: itz}}
