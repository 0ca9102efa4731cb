# T12: external water pressure on a side face against the bottom (runs/scene_pressure_direction/report.md).
suite: scene_pressure_direction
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
