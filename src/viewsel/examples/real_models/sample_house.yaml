# viewsel run config: a sample house as Revit exported it (IFC4, millimetres, furniture, curtain walls, a roof
# storey), file untouched. The model is not part of viewsel (its licence is its authors'): get
# Ifc4_SampleHouse.ifc from the public repository youshengCode/IfcSampleFiles and put it beside this file.
# docs/bim.md: "Real models: the site section".
name: sample_house
bim: Ifc4_SampleHouse.ifc
robots:
  construction:
    base_position: auto
    auto_base_tries: 25           # a 4.9 m glazing panel: the first few bases stand too near for the forearm
  supervising:
    fleet:
      - {id: sr1, start: [-1.0, 3.5]}
      - {id: sr2, start: [0.5, 0.0]}
plan:
  install_clearance: 0.05         # the model has the two curtain walls overlap 4 cm at their corner
site:
  exclude:
    - {storey: Roof}              # its slab is the ground floor's ceiling at 2.5 m (the KR60-3 stands 2.91 m)
    - {ifc_class: IfcFurnishingElement}
    - {ifc_class: IfcCovering}    # the suspended ceilings
    - {ifc_class: IfcDoor}        # not in yet: the rooms connect
    - {ifc_class: IfcWindow}
  targets:
    - {select: {name: "*285684"}, order: 1}   # the south curtain wall, 4.9 x 0.065 x 2.75 m (plates and mullions)
  materials:
    from_targets: {position: [-3.2, 1.65, 0.0], yaw_deg: 90}   # its copy stands in the living room, facing west
simulate:
  enabled: false
