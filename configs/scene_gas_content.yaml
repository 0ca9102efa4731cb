# T13: initial gas content 3 / 10 / 30 % (runs/scene_gas_content/report.md).
suite: scene_gas_content
scenes:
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
