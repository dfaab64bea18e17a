"""Stage `adapt` (the paper's §7): the config's known intrusions, each answered as it arrives; writes adapt/.

Reads the op's ``op.json``, ``trajectory.npz``, ``env_ogm.npz``, ``candidates.npz``,
``poses.npz`` and ``assignment.json``, and the run config's ``adapt.intrusions``
of this op (with their point files). It runs an adaptation session
(``adapt.session``): starting where allocate left the robots, each intrusion is
reported when it arrives (its ``at``, else the first state of its window), in
state order, and answered by a re-selection for the states that remain
(``adapt.reselect``). It writes, as `viewsel adapt --follow` fed the same
intrusions would:

- ``adapt/NNN.json``: one per decision (docs/formats.md, "Adaptation");

with ``adapt.plan_ahead`` the plan (filter .. allocate) already knew them, and the session instead splits the
op's schedule where a move pays, at most ``adapt.max_moves`` times (``Session.plan_ahead``); it then writes
- ``adapt/adapt.json``: the intrusions, the decisions in brief, the schedule (the
  viewpoint set from each state on) and the whole op's C(V) and AvgVis for the
  plan without intrusions (``planned``), the plan kept with them (``kept``) and
  the adapted schedule (``adapted``);
- ``adapt_masks.npz``: the mask cache (``adapt.cache``), cast on the first run.

An op no intrusion enters gets an ``adapt/adapt.json`` with no decisions and its
plan as the schedule (no cache is cast for it).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from viewsel.adapt.cache import CACHE
from viewsel.adapt.intrusions import config_intrusions, parse_line
from viewsel.adapt.reselect import Reselector, fleet_after_allocate
from viewsel.adapt.session import Session, decision_name, replay_order, summary_files, write_files
from viewsel.config.schema import RunConfig
from viewsel.io.errors import ViewselError
from viewsel.io.staged import StagedOutputs
from viewsel.records.op import Op
from viewsel.run.provenance import Outcome
from viewsel.run.registry import stage

STAGE = "adapt"


def open_session(op_dir: Path, cfg: RunConfig, console=None) -> Session:
    """A session on the op, its mask cache read or cast (with a progress bar over the states on ``console``)."""
    op = Op(op_dir)
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
    with Progress(*columns, console=console if console is not None else Console(stderr=True),
                  transient=True) as progress:
        task = progress.add_task(f"adapt {op.name}: the mask cache ({op.candidates.M} candidates x "
                                 f"{op.trajectory.K} states)", total=op.trajectory.K)
        r = Reselector(op_dir, cfg, on_state=lambda i: progress.advance(task))
    return Session(op_dir, cfg, r)


def describe(summary: dict) -> str:
    """One line: the decisions, the moves and the whole op's score planned, kept and adapted."""
    score = summary["score"]
    name = "AvgVis" if score == "avg_visibility" else "C(V)"
    moves = [d for d in summary["decisions"] if d["moved"]]
    ms = [d["decision_ms"] for d in summary["decisions"]]
    head = f"{len(summary['decisions'])} event(s), the robots moved {len(moves)} time(s)"
    if moves:
        head += " (at state " + ", ".join(str(d["state"]) for d in moves) + ")"
    if not summary["decisions"]:
        return head
    return (f"{head}; {name} over the op: planned {summary['planned'][score]:.3f}, kept with the intrusions "
            f"{summary['kept'][score]:.3f}, adapted {summary['adapted'][score]:.3f}; decisions "
            f"{float(np.median(ms)):.0f} ms median")


def run(op_dir: Path, cfg: RunConfig, console=None) -> Outcome:
    """Answer the config's intrusions of this op; write adapt/ (the runner writes the manifest)."""
    op = Op(op_dir)
    found = config_intrusions(cfg, op.name)
    inputs = [op.run_dir / f.removeprefix("run:") if f.startswith("run:") else op.path(f)
              for f in stage(STAGE).inputs] + [cfg.resolve(i.spec.file) for i in found if i.kind == "points"]
    outputs = [op.path("adapt/adapt.json")]
    if not found:
        fleet = fleet_after_allocate(op, cfg)
        summary = {"op": op.name, "kind": op.info.kind, "n_states": op.trajectory.K, "intrusions": [],
                   "decisions": [], "schedule": [{"first": 0, "last": op.trajectory.K - 1, "cameras": fleet.cameras,
                                                  "robots": dict(zip([r.id for r in fleet.robots], fleet.holding))}]}
        files = {"adapt/adapt.json": summary}
        message = f"adapt {op.name}: no intrusion enters this op; wrote {op.path('adapt/adapt.json')}"
    else:
        session = open_session(op.dir, cfg, console)
        if cfg.adapt.plan_ahead:  # the plan knew them: split the schedule where a move pays
            session.plan_ahead(found)
        else:
            for event in replay_order(found, op.trajectory.t):
                session.handle(event, f"{cfg.source or 'the run config'}: adapt.intrusions {event.id!r}")
        files = summary_files(session)
        summary = files["adapt/adapt.json"]
        outputs += [op.path(rel) for rel in files if rel != "adapt/adapt.json"] + [op.path(CACHE)]
        message = f"adapt {op.name}: {describe(summary)}; wrote {op.path('adapt/adapt.json')}"
    with StagedOutputs(op.dir, replaces=("adapt/*",)) as st:
        write_files(files, lambda rel: st / rel)
    return Outcome(message, inputs=inputs, outputs=outputs)


# --------------------------------------------------------------------------- `viewsel adapt --intrusions FILE|-`, `--follow`


def _fresh_folder(op: Op) -> None:
    """A new session replaces the last one's adapt/ (as a stage that runs again replaces its files)."""
    folder = op.path("adapt")
    if folder.is_dir():
        for f in folder.iterdir():
            if f.is_file() and (f.suffix in (".json", ".npy")):
                f.unlink()


def adapt_events(op_dir: Path, cfg: RunConfig, events: list, where: str, console=None) -> tuple[str, dict]:
    """Answer ``events`` (intrusions and leaves, in the order given) in one session; write adapt/ all together.
    Returns (one line for the user, adapt/adapt.json's content)."""
    session = open_session(Path(op_dir), cfg, console)
    for n, event in enumerate(events, start=1):
        session.handle(event, f"{where}, event {n} ({event.id!r})")
    files = summary_files(session)
    op = session.r.op
    with StagedOutputs(op.dir, replaces=("adapt/*",)) as st:
        write_files(files, lambda rel: st / rel)
    summary = files["adapt/adapt.json"]
    return f"adapt {op.name}: {describe(summary)}; wrote {op.path('adapt/adapt.json')}", summary


def follow(op_dir: Path, cfg: RunConfig, lines, emit, base_dir: Path, console=None) -> dict:
    """``--follow``: each line of ``lines`` an event, each answered at once by ``emit(dict)`` (one JSON line:
    ``ok`` true with the decision, or ``ok`` false with the line and the error, the session going on); each
    decision lands as adapt/NNN.json when it is made, adapt/adapt.json when the input ends (or the command is
    stopped). Returns the summary."""
    session = open_session(Path(op_dir), cfg, console)
    op = session.r.op
    first = True
    try:
        for n, line in enumerate(lines, start=1):
            where = f"stdin line {n}"
            try:
                event = parse_line(line, where, base_dir)
                if event is None:
                    continue
                answer = session.handle(event, where)
            except ViewselError as e:
                emit({"ok": False, "line": n, "error": str(e)})
                continue
            if first:
                _fresh_folder(op)
                first = False
            write_files({decision_name(answer["decision"]): answer}, op.path)
            emit({"ok": True, **answer})
    finally:
        if not first or session.answers:
            done = {decision_name(a["decision"]) for a in session.answers}
            write_files({k: v for k, v in summary_files(session).items() if k not in done}, op.path)
    return session.summary()
