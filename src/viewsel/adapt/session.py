"""An adaptation session: intrusion events in, one re-selection each out, the op's state kept between them.

A session starts where allocate left the op (the robots at their viewpoints of
assignment.json, nothing intruding) and takes events in the order they are
reported:

- an intrusion arrives (``Intrusion``): it joins the active ones, reported at its
  ``at`` (default: the first state of its window, or the last event's state if that is later);
- one leaves (``Leave``): it is dropped from that state (``at``; default: the
  state of the last event), its window ending there.

Each event is answered at its state by ``Reselector.decide`` over the states
that remain, with every intrusion still active; the robots move if the answer
says so, and the next event starts from there. Events must come in time order:
an event reported before the last one is one clear error. ``viewsel adapt``
(a file, or ``--follow`` on standard input) and run-all's ``adapt`` stage (the
config's ``adapt.intrusions``, each reported when it arrives) both run one.
"""

from __future__ import annotations

import dataclasses
import io
from pathlib import Path
from typing import Optional, Union

import numpy as np

from viewsel.adapt.intrusions import Intrusion, Leave
from viewsel.adapt.reselect import Fleet, Reselector, fleet_after_allocate
from viewsel.config.schema import RunConfig
from viewsel.io.errors import ViewselError
from viewsel.io.files import atomic_write_bytes, write_json

Event = Union[Intrusion, Leave]


def report_state(event: Event, t: np.ndarray, last: int) -> int:
    """The op's state an event is answered at: its ``at``; else a leave at ``last`` (the last event's state), an
    arrival at the first state of its window, or at ``last`` if that has passed (an intrusion there since
    before it was reported is reported now)."""
    if isinstance(event, Leave):
        return last if event.at is None else int(event.at)
    if event.spec.at is not None:
        return int(event.spec.at)
    first, last_state = event.window(t)
    return max(first, last) if first <= last_state else max(len(t) - 1, last)


def replay_order(events: list[Event], t: np.ndarray) -> list[Event]:
    """Events as they are reported: by state, ties in the order given (run-all's replay of the config's)."""
    states = [report_state(e, t, 0) for e in events]
    return [events[i] for i in sorted(range(len(events)), key=lambda i: (states[i], i))]


def _ended(intrusion: Intrusion, state: int, t: np.ndarray) -> Intrusion:
    """The intrusion with its window cut to end just before ``state`` (it has left); empty if it never came."""
    first, _ = intrusion.window(t)
    window = [first, state - 1] if state > first else [len(t), len(t)]
    return dataclasses.replace(intrusion, spec=intrusion.spec.model_copy(update={"states": window, "times": None}))


class Session:
    """The events of one op so far: the fleet, the intrusions, the answers."""

    def __init__(self, op_dir: Path | str, cfg: RunConfig, reselector: Optional[Reselector] = None):
        self.r = reselector or Reselector(op_dir, cfg)
        self.cfg = cfg
        self.fleet: Fleet = fleet_after_allocate(self.r.op, cfg)
        self.r.plain(self.fleet.cameras)  # the held set's own Vis, asked at every event: once, before any
        self.start: Fleet = self.fleet
        self.intrusions: dict[str, Intrusion] = {}
        self.gone: dict[str, Intrusion] = {}
        self.state = 0
        self.answers: list[dict] = []

    @property
    def op_name(self) -> str:
        return self.r.op.name

    def handle(self, event: Event, where: str = "") -> dict:
        """Answer one event; the answer (``adapt/NNN.json``'s content) names it under ``event``."""
        where = where or self.op_name
        t = self.r.t
        state = report_state(event, t, self.state)
        if state >= self.r.K:
            raise ViewselError(f"{where}: reported at state {state}, after the op's last state {self.r.K - 1}; give "
                               "`at` (or a window) within the op")
        if state < self.state:
            raise ViewselError(f"{where}: reported at state {state}, before the last event's state {self.state}; "
                               "give the events in time order")
        if isinstance(event, Leave):
            if event.id not in self.intrusions:
                known = ", ".join(sorted(self.intrusions)) or "none"
                raise ViewselError(f"{where}: no active intrusion is called {event.id!r} (active: {known})")
            self.gone[event.id] = _ended(self.intrusions.pop(event.id), state, t)
            what = {"leave": event.id, "at": state}
        else:
            if event.spec.op is not None and event.spec.op != self.op_name:
                raise ViewselError(f"{where}: intrusion {event.id!r} names op {event.spec.op}, not {self.op_name}; "
                                   "give it to that op's folder, or drop `op`")
            if event.id in self.intrusions:
                raise ViewselError(f"{where}: an intrusion called {event.id!r} is already there; give a new `id`, "
                                   "or send {\"leave\": ID} first")
            self.intrusions[event.id] = event
            what = {"arrive": event.id, "kind": event.kind, "at": state}
        self.state = state
        answer, self.fleet = self.r.decide(list(self.intrusions.values()), state, self.fleet)
        answer = {"decision": len(self.answers) + 1, "event": what, **answer}
        self.answers.append(answer)
        return answer

    def intrusion_specs(self) -> list[dict]:
        """Every intrusion the session saw (those that left with their cut windows), as JSON data."""
        out = []
        for i in list(self.gone.values()) + list(self.intrusions.values()):
            out.append(i.spec.model_dump(mode="json", exclude_none=True))
        return out

    def plan_ahead(self, intrusions: list[Intrusion]) -> None:
        """``adapt.plan_ahead``: the intrusions known from the start; the op's schedule splits where a move pays
        (at most ``adapt.max_moves`` times), each split at a state where an intrusion comes or goes. Greedy: of
        the states left, the move whose gain over the rest of the op, weighted by the share of the op it holds
        for, is largest goes first; a gain of ``adapt.min_gain`` or less is no move."""
        r, K, t = self.r, self.r.K, self.r.t
        for i in intrusions:
            self.intrusions[i.id] = i
        cuts = set()
        for i in intrusions:
            first, last = i.window(t)
            if first <= last:
                cuts |= {first, last + 1}
        cuts = sorted(c for c in cuts if 0 < c < K)
        score = "avg_visibility" if r.is_place else "coverage"
        for _ in range(self.cfg.adapt.max_moves):
            best = None
            for c in cuts:
                if c <= self.state:
                    continue
                answer, fleet = r.decide(intrusions, c, self.fleet, react=False)
                if not answer["moved"]:
                    continue
                worth = (float(answer["after"][score]) - float(answer["before"][score])) * (K - c) / K
                if best is None or worth > best[0]:
                    best = (worth, c, answer, fleet)
            if best is None:
                break
            _, c, answer, self.fleet = best
            self.state = c
            self.answers.append({"decision": len(self.answers) + 1, "event": {"planned": True, "at": c}, **answer})

    def everyone(self) -> list[Intrusion]:
        """Every intrusion of the session as it turned out (those that left, with their windows cut)."""
        return list(self.gone.values()) + list(self.intrusions.values())

    def schedule(self) -> list[dict]:
        """The viewpoint sets over the op: from each state at which the robots moved, the candidates they hold."""
        segments = [{"first": 0, "cameras": self.start.cameras, "robots": dict(zip(
            [r.id for r in self.start.robots], self.start.holding))}]
        for a in self.answers:
            if a["moved"]:
                held = {m["robot"]: m["candidate"] for m in a["moves"]}
                segments.append({"first": a["state"], "cameras": a["after"]["cameras"], "robots": held,
                                 "decision": a["decision"]})
        for seg, nxt in zip(segments, segments[1:] + [None]):
            seg["last"] = (nxt["first"] if nxt is not None else self.r.K) - 1
        return [s for s in segments if s["last"] >= s["first"]]

    def summary(self) -> dict:
        """``adapt/adapt.json``: the intrusions, each decision in brief, the schedule and the whole op's metrics
        (the plan without intrusions, the plan kept with them, the adapted schedule with them)."""
        r, K = self.r, self.r.K
        every = self.everyone()
        all_states = np.arange(K)
        planned = r.set_metrics([], self.start.cameras, all_states)
        kept = r.set_metrics(every, self.start.cameras, all_states)
        schedule = self.schedule()
        per, cov = [], []
        for seg in schedule:
            m = r.set_metrics(every, seg["cameras"], np.arange(seg["first"], seg["last"] + 1))
            seg["avg_visibility"] = m["avg_visibility"]
            seg["coverage"] = m["coverage"]
            per += m.get("visibility_per_state", [])
            cov.append((m["coverage"], seg["last"] - seg["first"] + 1))
        score = "avg_visibility" if r.is_place else "coverage"

        def brief(m: dict) -> dict:
            return {k: m[k] for k in ("cameras", "coverage", "avg_visibility", "visibility_per_state") if k in m}

        adapted = {"coverage": float(sum(c * n for c, n in cov) / K),
                   "avg_visibility": float(np.mean(per)) if r.is_place else None}
        if r.is_place:
            adapted["visibility_per_state"] = [round(float(v), 6) for v in per]
        return {
            "op": self.op_name, "kind": r.op.info.kind, "n_states": K, "score": score,
            "intrusions": self.intrusion_specs(),
            "decisions": [{"decision": a["decision"], "event": a["event"], "state": a["state"],
                           "moved": a["moved"], "reason": a["reason"], "decision_ms": a["decision_ms"],
                           "before": a["before"].get(score), "after": a["after"].get(score),
                           "moves": [{"robot": m["robot"], "candidate": m["candidate"],
                                      "path_length": round(m["path_length"], 3)} for m in a["moves"] if m["moves"]]}
                          for a in self.answers],
            "schedule": schedule,
            "planned": brief(planned), "kept": brief(kept), "adapted": adapted,
            "mask_cache": {"file": r.cache.path.name, "size_mb": round(r.cache.size_mb, 4)},
        }


def decision_name(n: int) -> str:
    """``adapt/NNN.json`` of the n-th decision (from 1)."""
    return f"adapt/{n:03d}.json"


def summary_files(session: Session) -> dict[str, object]:
    """What ``adapt/`` holds after a session, by path relative to the op folder: each decision's JSON, the
    summary ``adapt/adapt.json`` and, for each point-cloud intrusion, its points as ``adapt/<id>.npy`` (the
    summary names them there, so the folder stands on its own)."""
    out: dict[str, object] = {decision_name(a["decision"]): a for a in session.answers}
    summary = session.summary()
    clouds = {i.id: i.points for i in session.everyone() if i.kind == "points"}
    for spec in summary["intrusions"]:
        if spec["kind"] == "points":
            spec["file"] = f"{spec['id']}.npy"
            out[f"adapt/{spec['id']}.npy"] = clouds[spec["id"]]
    out["adapt/adapt.json"] = summary
    return out


def write_files(files: dict[str, object], path_of) -> list[Path]:
    """Write ``summary_files``' content, each at ``path_of(relative path)`` (a staging folder's, or the op
    folder's own), each file atomically."""
    written = []
    for rel, content in files.items():
        path = Path(path_of(rel))
        path.parent.mkdir(parents=True, exist_ok=True)
        if rel.endswith(".npy"):
            buf = io.BytesIO()
            np.save(buf, np.asarray(content, dtype=np.float64), allow_pickle=False)
            atomic_write_bytes(path, buf.getvalue())
        else:
            write_json(path, "adaptation", content)
        written.append(path)
    return written
