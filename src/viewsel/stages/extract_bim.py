"""Stage `extract-bim` (paper §3.2, §3.3): a BIM file to bim/scene.json, bim/meshes/*.ply and the grid M(E).

Reads a Rhino ``.3dm``, an ``.ifc`` or a viewsel ``.yaml`` scene (see
``viewsel.bim`` for the attribute keys), converts it to metres, computes every
element's frame, merges the floor's top faces into polygons and voxelises
points sampled on every as-built and material mesh (not the targets: they are
not built yet) into M(E). Everything is checked before anything is written, and
written through one staging folder, so a failure leaves the run folder as it was.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from viewsel.bim.build import build_objects
from viewsel.bim.floor import floor_polygons, polygons_to_json
from viewsel.bim.ifc import read_ifc
from viewsel.bim.rhino import read_rhino
from viewsel.bim.scene import GRID_FILE, MESH_DIR, SCENE_FILE, SceneObject, grid_from_meshes
from viewsel.bim.select import assign, complete
from viewsel.bim.source import BimSource, unit_scale
from viewsel.bim.yaml_scene import read_yaml_scene
from viewsel.config.schema import RunConfig
from viewsel.config.site import SiteConfig
from viewsel.geometry.ogm import Grid, empty_grid, save_grid
from viewsel.io.bounded import regular_file
from viewsel.io.errors import ViewselError
from viewsel.io.files import sha256_file, write_json, write_ply
from viewsel.io.staged import StagedOutputs
from viewsel.planning.construction import base_of
from viewsel.run.provenance import Outcome

STAGE = "extract-bim"
FORMATS = {".3dm": "rhino", ".ifc": "ifc", ".yaml": "yaml", ".yml": "yaml"}


def read_bim(bim_file: Path, site=None) -> BimSource:
    """Read a BIM file with the reader its extension names; ``site``: the run config's site section (what it
    names and leaves out is applied while reading, ``bim.select.assign``)."""
    site = site or SiteConfig()
    bim_file = Path(bim_file)
    regular_file(bim_file, "BIM file", "pass an existing .3dm, .ifc or .yaml file")
    fmt = FORMATS.get(bim_file.suffix.lower())
    if fmt is None:
        raise ViewselError(f"{bim_file}: unknown BIM format '{bim_file.suffix}'; use .3dm (Rhino), .ifc (IFC)"
                           " or .yaml (viewsel scene)")
    if fmt == "rhino":
        return read_rhino(bim_file, site)
    if fmt == "ifc":
        return read_ifc(bim_file, site)
    src = read_yaml_scene(bim_file)
    for o in src.objects:
        o.ident = {"name": o.name, "tags": {k: str(v) for k, v in o.attributes.items()}}
    src.objects = assign(src.objects, site, bim_file)
    return src


def read_site(bim_file: Path, cfg: RunConfig) -> BimSource:
    """The BIM as the run config's site section makes it a task (``bim.select``): read, layers assigned, the
    section's targets framed, its materials made and its floor picked; ``notes`` gets its warnings."""
    src = read_bim(bim_file, cfg.site)
    if cfg.site.units is not None:
        scale = unit_scale(cfg.site.units, "site.units")
        factor = scale / src.scale
        for o in src.objects:
            o.vertices = np.asarray(o.vertices, dtype=np.float64) * factor
        src.units, src.scale = f"{cfg.site.units} by site.units, the file says {src.units}", scale

    def side_of(name: str, centre: np.ndarray, axis: np.ndarray) -> float:
        base = base_of(cfg, name)
        if base is not None:
            return float((np.asarray(base.position, dtype=np.float64) - centre)[:2] @ axis[:2]) or 1.0
        # base_position auto: the robot stands where it reaches the material too, so the side the rack is on;
        # else the side with the floor's middle (the building's inside, for a wall of its outline)
        materials = cfg.site.materials
        if materials is not None and not isinstance(materials, list):
            toward = np.asarray(materials.from_targets.position, dtype=np.float64)
        else:
            floors = [o for o in src.objects if str(o.attributes.get("role", "")).lower() == "floor" and len(o.vertices)]
            if not floors:
                return 1.0
            v = np.concatenate([o.vertices for o in floors])
            toward = (v.min(axis=0) + v.max(axis=0)) / 2.0
        return float((toward - centre)[:2] @ axis[:2]) or 1.0

    src.objects, notes = complete(src.objects, cfg.site, src.scale, bim_file, side_of)
    src.notes += notes
    return src


def model_bounds(objects: list[SceneObject]) -> tuple[np.ndarray, np.ndarray]:
    """World box (lo (3,), hi (3,)) of every object's mesh (targets too), metres."""
    verts = np.concatenate([o.mesh_world()[0] for o in objects])
    return verts.min(axis=0), verts.max(axis=0)


def grid_bounds(objects: list[SceneObject], cfg: RunConfig) -> tuple[np.ndarray, np.ndarray]:
    """World box (lo (3,), hi (3,)) of M(E): every object (targets too), ``extract_bim.reach_radius`` around it
    sideways and up to that above its lowest point (where the construction robot may stand and reach: the bases
    are plan's, so a change of them does not extract the model again), plus the margin; nothing stands under the
    lowest object."""
    lo, hi = model_bounds(objects)
    ec = cfg.extract_bim
    grow = np.array([ec.reach_radius + ec.grid_margin, ec.reach_radius + ec.grid_margin, 0.0])
    top = max(float(hi[2]), float(lo[2]) + ec.reach_radius) + ec.grid_margin
    return lo - grow, np.array([hi[0] + grow[0], hi[1] + grow[1], top])


def environment_grid(objects: list[SceneObject], cfg: RunConfig) -> Grid:
    """M(E): the voxels holding points sampled on every as-built and material mesh (surface-only)."""
    ec = cfg.extract_bim
    lo, hi = grid_bounds(objects, cfg)
    shell = empty_grid(lo, hi, ec.voxel_size)
    solid = [o.mesh_world() for o in objects if o.layer in ("as_built", "material")]
    return grid_from_meshes(solid, like=shell, spacing=ec.sample_spacing)


def _source_json(src: BimSource, bim_file: Path, run_dir: Path) -> dict:
    rel = os.path.relpath(Path(bim_file).resolve(), Path(run_dir).resolve())
    return {"file": Path(rel).as_posix(), "format": src.format, "units": src.units, "scale_to_metres": src.scale,
            "sha256": sha256_file(bim_file)}


MIN_SITE_SPAN = 1.0
"""Metres: a model whose every side is shorter than this cannot hold a construction robot (the KR60-3 alone is
about 1 m across): its units were read wrong."""


MAX_SITE_SPAN = 1000.0
"""Metres: a model wider than this is a city, or its units were read wrong."""


def _unit_warnings(src, objects, polygons) -> list[str]:
    """What looks like a unit read wrong: a site over 1 km across, a floor of (almost) no area (one under
    ``MIN_SITE_SPAN`` across is refused by ``_check_scale``)."""
    lo, hi = model_bounds(objects)
    span = float((hi - lo).max())
    out = []
    if span > MAX_SITE_SPAN:
        out.append(f"the model spans {span / 1000:.1f} km read as {src.units}; is its unit right?")
    area = sum(p.area for p in polygons)
    if area < 1.0:
        out.append(f"the floor has {area:.2f} m2 read as {src.units}: too small for a supervising robot; is its "
                   "unit right, or is site.floor the slab meant?")
    return out


def _check_scale(bim_file: Path, src, objects) -> None:
    """Refuse a model too small to be a site, with its size and the likely cause (a unit read wrong)."""
    lo, hi = model_bounds(objects)
    span = hi - lo
    if float(span.max()) < MIN_SITE_SPAN:
        raise ViewselError(f"{bim_file}: the model spans only {' x '.join(f'{1000 * x:.0f}' for x in span)} mm read as "
                           f"{src.units}: a site is metres across; check the model's units (a model in metres read "
                           "as millimetres comes out 1000 times too small)")


def run(run_dir: Path, cfg: RunConfig, console=None) -> Outcome:
    """Extract the config's BIM (``cfg.bim_path``) into ``run_dir/bim/``; returns its summary line, the BIM it
    read and the files it wrote."""
    bim_file, run_dir = cfg.bim_path, Path(run_dir)
    src = read_site(bim_file, cfg)
    objects = build_objects(src)
    _check_scale(bim_file, src, objects)
    polygons = floor_polygons([o.mesh_world() for o in objects if o.is_floor], cfg.extract_bim.floor_top_tolerance)
    if not polygons:
        floors = ", ".join(o.name for o in objects if o.is_floor)
        raise ViewselError(f"{bim_file}: the floor object(s) {floors} have no upward-facing top face; give the floor"
                           " slab a closed mesh whose top triangles face up (+z)")
    src.notes += [f"warning: {w}" for w in _unit_warnings(src, objects, polygons)]
    grid = environment_grid(objects, cfg)
    scene = {
        "source": _source_json(src, bim_file, run_dir),
        "objects": [o.to_json() for o in objects],
        "floor_polygons": polygons_to_json(polygons),
    }

    # resolved, so a relative RUN_DIR such as '.' names the same folder throughout
    # replacing the meshes as a whole: those of objects an earlier extraction had and this one has not go too
    out_dir = run_dir.resolve()
    with StagedOutputs(out_dir, replaces=[f"bim/{MESH_DIR}/*.ply"]) as st:
        bim_dir = st / "bim"
        staged = [write_json(bim_dir / SCENE_FILE, "scene", scene)]
        for o in objects:
            v, f = o.mesh_local()
            staged.append(write_ply(bim_dir / o.mesh, v, f))
        staged.append(save_grid(bim_dir / GRID_FILE, grid))
        # where they land, named from run_dir as given (not resolved), as the manifest beside them is
        outputs = [run_dir / "bim" / p.relative_to(bim_dir) for p in staged]

    if console is not None:  # once the files are written: an error after a warning is the only line
        for w in (n for n in src.notes if n.startswith("warning: ")):
            console.print(w, markup=False, highlight=False, soft_wrap=True)
    counts = {k: sum(o.layer == k for o in objects) for k in ("as_built", "material", "target")}
    area = sum(p.area for p in polygons)
    notes = "".join(f"; {n}" for n in src.notes)
    message = (f"extract-bim: {bim_file.name} ({src.format}, {src.units}): {counts['as_built']} as-built,"
               f" {counts['material']} materials, {counts['target']} targets; floor {len(polygons)} polygon(s),"
               f" {area:.1f} m2; M(E) {'x'.join(map(str, grid.shape))} voxels of {grid.voxel_size:g} m,"
               f" {int(grid.occupied.sum())} occupied{notes} -> {run_dir / 'bim'}")
    return Outcome(message, inputs=[bim_file], outputs=outputs)
