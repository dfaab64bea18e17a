# viewsel run config: a compas_timber example as its author saved it (Rhino 7, two wall surfaces with door and
# window openings on layer Default, no user strings), file untouched. The model is not part of viewsel (its
# licence is its authors'): get examples/Ass_from_srf_V2.3dm from the public repository gramaziokohler/compas_timber
# and put it beside this file. docs/bim.md: "Real models: the site section".
name: compas_timber_walls
bim: Ass_from_srf_V2.3dm
robots:
  construction:
    base_position: auto
  supervising:
    fleet:                        # a 10.45 x 3.97 m wall: three robots cover it (two reach C(V) = 0.93)
      - {id: sr1, start: [-2.0, -8.0]}
      - {id: sr2, start: [8.0, -8.0]}
      - {id: sr3, start: [12.0, 2.0]}
site:
  units: cm                       # the file says millimetres, but only in centimetres is its door 2.59 m tall
  targets:
    - {select: {object_id: d03d8e08-*}, order: 1}   # the south wall surface (Rhino object id)
  materials:
    from_targets: {position: [5.58, -6.59, 0.1], yaw_deg: 15.4}   # parallel to the wall, 4 m in front of it
  surface_thickness: 0.12         # the surfaces become 0.12 m panels
  floor: {height: 0.0, polygon: [[-12, -14], [16, -14], [16, 10], [-12, 10]]}   # the file has no floor
filter:
  c_single_target: 0.25           # no single camera sees 40 % of a 10 m wall (Eq. 12)
simulate:
  enabled: false
