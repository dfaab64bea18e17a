# viewsel run config: the KIT "FZK-Haus" as ArchiCAD exported it (IFC4, metres, two storeys), file untouched.
# The model is not part of viewsel (its licence is its authors'): get AC20-FZK-Haus.ifc from the public
# repository imlerith01/Utilities and put it beside this file. docs/bim.md: "Real models: the site section".
name: fzk_haus
bim: AC20-FZK-Haus.ifc
robots:
  construction:
    base_position: auto          # plan searches the floor for the base (docs/bim.md: "Real models: the site section")
  supervising:
    fleet:
      - {id: sr1, start: [9.0, 2.0]}
      - {id: sr2, start: [5.0, 1.0]}
site:
  exclude:
    - {storey: Dachgeschoss}     # the upper storey: its slab is the ground floor's ceiling (2.7 m; the KR60-3 stands 2.91 m)
    - {name: Unterzug-1}         # the beam resting on the wall's end comes after the wall
    - {ifc_class: IfcDoor}       # doors and windows are not in yet: the rooms connect
    - {ifc_class: IfcWindow}
  targets:
    - {select: {name: Wand-Int-ERDG-5}, order: 1}   # 3.5 x 0.24 x 2.5 m, meets the outer wall at its west end
  materials:
    from_targets: {position: [3.98, 2.2, 0.0], yaw_deg: 90}   # its copy stands in the south room, facing west
simulate:
  enabled: false
