"""BIM input (paper §3.2, Table 1): one reader per format (Rhino, IFC, YAML) and one scene model.

Attribute keys, the same in every format (Rhino user strings, the IFC property
set ``Viewsel``, YAML object keys). Keys match ignoring case, spaces, ``_``
and ``-`` (``PickDirection`` = ``pick_direction``). Vectors are three (or
four) numbers, in text ``"0, -1, 0"``; lengths are in the file's unit.

=================  ==========  ===============================================
key                layers      meaning
=================  ==========  ===============================================
role               as-built    ``floor`` for the slab(s) the supervising robots
                               stand on: their top faces give the floor polygons
type               materials,  element type; a target is built from a material
                   targets     of the same type (required)
position           materials,  the element's centre, world (default: the centre
                   targets     of its mesh's box in its own frame)
rotation           materials,  its rotation as a quaternion ``w, x, y, z``;
                   targets     or ``rotation_rpy_deg``: roll, pitch, yaw in
                               degrees (fixed axes X, Y, Z). Materials: default
                               identity (IFC: the element's placement). Targets:
                               default from the normal; +y must equal the normal
pick_direction     materials   world direction the gripper moves along to touch
                               the material (required)
offset             materials   distance from the element's centre back to the
                               face the gripper touches, e.g. half its thickness
                               (required)
normal             targets     face normal of the installed element, pointing to
                               the side the robot installs from (required)
order              targets     1, 2, ...: the installation sequence (required)
=================  ==========  ===============================================

An element's own frame: x along its length, y along its thickness (its face
normal), z along its height, origin at its centre. Meshes are stored in that
frame (``bim/meshes/<name>.ply``); as-built objects keep world coordinates.
"""
