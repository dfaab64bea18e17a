"""The stage registry: every stage's name, config section, files read and written, and how to call it.

The CLI, ``run-all``, the Makefile chain (mk/config_stamps.py writes its per-op
rules' table from it), the summary and the tests read this one table, so adding a stage is one entry here and one
module in ``viewsel.stages`` with a ``run(target, cfg, console=None) -> Outcome`` function:

- ``target``: the run folder for the run-level stages (extract-bim takes the BIM
  file from ``cfg.bim_path``), an op folder (``RUN_DIR/ops/NN_kind_target``) for
  the per-op stages;
- ``cfg``: the validated ``RunConfig``;
- ``console``: a rich Console for progress bars (run-all passes its own, so they nest).

It returns a ``provenance.Outcome``: one line for the user (further lines are
details) and the files it read and wrote. The runner writes the stage's manifest
from it and decides freshness (``run.provenance``); no stage writes a manifest.
Stage modules never import each other; shared code lives in the layers below.
This module imports no stage either (a stage is loaded when it runs), nor anything of viewsel: the CLI
builds its commands from it at start-up.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Literal, Optional


@dataclass(frozen=True)
class Stage:
    """One stage of the pipeline (see the module docstring for the ``run`` contract)."""

    name: str
    """the CLI command, e.g. ``sample-poses``"""
    module: str
    """the module of ``viewsel.stages`` that implements it, e.g. ``sample_poses``"""
    section: str
    """its own config section, e.g. ``sample_poses`` (it also reads seed, camera and robots)"""
    scope: Literal["run", "op"]
    """``run``: once for the run folder; ``op``: once per op folder"""
    inputs: tuple[str, ...]
    """files it reads: relative to its target folder, ``run:`` relative to the run folder, ``prev:`` in the
    previous op's folder (the Makefile chain makes its prerequisites of them)"""
    outputs: tuple[str, ...]
    """files it writes, relative to its target folder; the first is the one the Makefile chain targets"""
    manifest: str
    """its manifest, relative to its target folder"""
    summary: str
    """one line for ``--help`` and the docs"""
    optional: bool = False
    """whether a config key can leave it out of run-all (simulate: ``simulate.enabled``; adapt: runs only with
    ``adapt.intrusions``)"""

    def inputs_for(self, cfg=None) -> tuple[str, ...]:
        """``inputs`` under a config: optimize with the `travel` objective also reads the poses, the grid, the
        trajectory, the scene and the previous op's assignment.json (the robots' ways start where it left them);
        sample-poses for a fleet with a drone reads the op's grid; simulate with intrusions reads adapt/adapt.json."""
        if self.name == "optimize" and cfg is not None and "travel" in cfg.optimize.objectives:
            return self.inputs + ("poses.npz", "env_ogm.npz", "trajectory.npz", "run:bim/scene.json",
                                  "prev:assignment.json")
        if self.name == "simulate" and cfg is not None and cfg.adapt.enabled:
            return self.inputs + ("adapt/adapt.json",)  # it draws the intrusions and renders the adapted sets
        if self.name == "sample-poses" and cfg is not None and any(
                m.aerial for m in cfg.robots.supervising.resolved_models()):
            return self.inputs + ("env_ogm.npz",)  # a drone samples over the op's grid
        return self.inputs

    def load(self) -> ModuleType:
        """The stage's module (imported now, with its heavy dependencies)."""
        return importlib.import_module(f"viewsel.stages.{self.module}")

    def enabled(self, cfg) -> bool:
        """Whether run-all and the Makefile chain run it under ``cfg``."""
        return not self.optional or bool(getattr(cfg, self.section).enabled)

    def manifest_path(self, target: Path | str) -> Path:
        return Path(target) / self.manifest


STAGES: tuple[Stage, ...] = (
    Stage("extract-bim", "extract_bim", "extract_bim", "run", ("run:<bim file>",),
          ("bim/scene.json", "bim/meshes/*.ply", "bim/env_ogm.npz"),
          "bim/extract-bim.manifest.json",
          "Extract the BIM's as-built, materials and targets into bim/scene.json, bim/meshes/ and the grid M(E)."),
    Stage("plan", "plan", "plan", "run", ("bim/scene.json", "bim/meshes/*.ply", "bim/env_ogm.npz"),
          ("ops/NN_kind_target/op.json", "ops/NN_kind_target/trajectory.npz", "ops/NN_kind_target/env_ogm.npz"),
          "ops/plan.manifest.json",
          "Plan the construction robot's pick and place trajectories; writes ops/NN_kind_target/."),
    Stage("sample-poses", "sample_poses", "sample_poses", "op", ("op.json", "trajectory.npz", "run:bim/scene.json"),
          ("poses.npz",), "sample-poses.manifest.json",
          "Sample camera poses in the supervising robots' configuration space (Eq. 10 pre-filter); writes poses.npz."),
    Stage("filter", "filter", "filter", "op", ("op.json", "trajectory.npz", "env_ogm.npz", "poses.npz"),
          ("candidates.npz",), "filter.manifest.json",
          "Filter poses by coverage (Eq. 11, 12) and collision; writes candidates.npz."),
    Stage("optimize", "optimize", "optimize", "op", ("op.json", "candidates.npz"), ("pareto.json",),
          "optimize.manifest.json",
          "Find the Pareto front of coverage and distance (NSGA-II or exact); writes pareto.json."),
    Stage("visibility", "visibility", "visibility", "op",
          ("op.json", "trajectory.npz", "env_ogm.npz", "candidates.npz", "pareto.json", "poses.npz"),
          ("selection.json", "visibility.npz"), "visibility.manifest.json",
          "Ray-cast the held element's visibility (Eq. 4-7) and select a solution; writes selection.json."),
    Stage("allocate", "allocate", "allocate", "op",
          ("selection.json", "env_ogm.npz", "prev:assignment.json", "run:bim/scene.json", "trajectory.npz"),
          ("assignment.json", "control.json", "allocation.png"), "allocate.manifest.json",
          "Assign the selected viewpoints to supervising robots by path cost; writes assignment.json and control.json."),
    Stage("adapt", "adapt", "adapt", "op",
          ("op.json", "trajectory.npz", "env_ogm.npz", "candidates.npz", "poses.npz", "assignment.json",
           "run:bim/scene.json"),
          ("adapt/adapt.json", "adapt/*.json", "adapt/*.npy", "adapt_masks.npz"), "adapt.manifest.json",
          "Re-select the op's viewpoints as intrusions (workers, boxes, point clouds) enter and leave; writes adapt/.",
          optional=True),
    Stage("simulate", "simulate", "simulate", "op",
          ("op.json", "trajectory.npz", "assignment.json", "run:bim/scene.json"),
          ("sim/simulation.json", "sim/fused_cloud.ply", "sim/frames/*.png", "sim/cam*.gif", "sim/drive.gif",
           "sim/overview.png"),
          "simulate.manifest.json",
          "Replay the op in PyBullet: rendered RGB/depth frames, animations, a fused point cloud; writes sim/.",
          optional=True),
)
"""Every stage, in the order a run goes through them."""

SUMMARIZE = Stage("summarize", "summarize", "summarize", "run",
                  ("ops/*/op.json", "ops/*/selection.json", "ops/*/assignment.json", "ops/*/sim/simulation.json"),
                  ("summary.json", "summary.md", "report/"), "",
                  "Write summary.json, summary.md (the paper's Table 3) and report/; print Table 3.")
"""The last step of a run: it has no manifest and always runs (it only reads what the stages wrote)."""

BY_NAME: dict[str, Stage] = {s.name: s for s in STAGES + (SUMMARIZE,)}
RUN_STAGES: tuple[Stage, ...] = tuple(s for s in STAGES if s.scope == "run")
OP_STAGES: tuple[Stage, ...] = tuple(s for s in STAGES if s.scope == "op")


def stage(name: str) -> Stage:
    """The stage called ``name`` (its CLI command)."""
    return BY_NAME[name]


def writer_of(filename: str) -> Optional[Stage]:
    """The per-op stage that writes ``filename`` (a file name in an op folder), for "run it first" hints."""
    for s in STAGES:
        if any(Path(o).name == filename for o in s.outputs):
            return s
    return None
