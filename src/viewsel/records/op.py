"""An op folder as one object: its records opened on first use, its scene and grids, its neighbours in the run."""

from __future__ import annotations

from functools import cached_property
from pathlib import Path
from typing import Optional

from viewsel.bim.scene import load_scene
from viewsel.geometry.ogm import load_grid
from viewsel.io.errors import ViewselError
from viewsel.records.arrays import Candidates, Poses, Trajectory, VisibilityArrays
from viewsel.records.docs import Assignment, OpInfo, ParetoSet, Selection, Simulation
from viewsel.run.folders import op_dirs, run_dir_of_op


class Op:
    """A handle on one op folder (``RUN_DIR/ops/NN_kind_target``) that opens each artifact once, checked.

    >>> op = Op("runs/case_study/ops/02_place_T1")
    >>> op.trajectory.K, op.candidates.M, op.selection.cameras[0]["base"]
    """

    def __init__(self, op_dir: Path | str):
        self.dir = Path(op_dir)
        if not (self.dir / "op.json").is_file():
            if not self.dir.exists():
                raise ViewselError(f"{self.dir}: op folder not found; pass RUN_DIR/ops/NN_kind_target after "
                                   "`viewsel plan`")
            raise ViewselError(f"{self.dir}: not an op folder (no op.json); pass RUN_DIR/ops/NN_kind_target after "
                               "`viewsel plan`")

    @property
    def name(self) -> str:
        return self.dir.name

    @property
    def run_dir(self) -> Path:
        return run_dir_of_op(self.dir)

    def path(self, name: str) -> Path:
        return self.dir / name

    @cached_property
    def info(self) -> OpInfo:
        return OpInfo.load(self.dir / "op.json")

    @cached_property
    def trajectory(self) -> Trajectory:
        tr = Trajectory.load(self.dir / "trajectory.npz")
        info = self.info
        if (tr.K, tr.L) != (int(info["K"]), int(info["L"])):
            raise ViewselError(f"{self.dir / 'trajectory.npz'}: K = {tr.K}, L = {tr.L} differ from op.json's "
                               f"{info['K']}, {info['L']}; re-run `viewsel plan {self.run_dir}`")
        return tr

    @cached_property
    def grid(self):
        return load_grid(self.dir / "env_ogm.npz")

    @cached_property
    def poses(self) -> Poses:
        return Poses.load(self.dir / "poses.npz")

    @cached_property
    def candidates(self) -> Candidates:
        info = self.info
        return Candidates.load(self.dir / "candidates.npz", int(info["K"]), int(info["L"]), info.is_place)

    @cached_property
    def pareto(self) -> ParetoSet:
        p = ParetoSet.load(self.dir / "pareto.json")
        p.check_against(self.candidates)
        return p

    @cached_property
    def selection(self) -> Selection:
        return Selection.load(self.dir / "selection.json")

    @cached_property
    def visibility(self) -> VisibilityArrays:
        return VisibilityArrays.load(self.dir / "visibility.npz")

    @cached_property
    def assignment(self) -> Assignment:
        return Assignment.load(self.dir / "assignment.json")

    @cached_property
    def simulation(self) -> Simulation:
        return Simulation.load(self.dir / "sim" / "simulation.json")

    @cached_property
    def scene(self):
        return load_scene(self.run_dir)

    @property
    def scene_path(self) -> Path:
        return self.run_dir / "bim" / "scene.json"

    @cached_property
    def previous(self) -> Optional["Op"]:
        """The op before this one in the run (None for the first)."""
        ops = op_dirs(self.run_dir)
        names = [p.name for p in ops]
        if self.name not in names:
            return None
        i = names.index(self.name)
        return Op(ops[i - 1]) if i > 0 else None
