# T14: high (4 MPa) against low (0.14 MPa) inlet pressure, with and without ITZ (runs/scene_inlet_pressure/report.md).
suite: scene_inlet_pressure
scenes:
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
