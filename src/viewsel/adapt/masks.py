"""What intrusions hide: the op's Vis(p_k, v_n) (Eq. 6) and coverage (Eq. 2) masks, less the sight lines they block.

An intrusion adds a solid to the site at some states. A point seen from camera n
stays seen unless an active intrusion meets the segment from the camera centre
to the point more than ``visibility.epsilon`` before it, the same rule
``visibility.model`` applies to the BIM's geometry (``meshcast.segment_rays``:
the segment shortened by epsilon, a segment no longer than epsilon seen whatever
it meets). The same test takes G(s)'s envelope points out of a camera's coverage:
a worker between the camera and the robot hides the robot's corner behind them.

Only the segments an intrusion can reach are tested exactly. The targets come in
groups (a box's 8 corners, the element's P points) with a bounding ball each;
a camera's segments to a group all lie within the ball's radius of the segment
to its centre, so a pair whose centre segment stays farther than the ball's radius
from the intrusion (grown by that radius: ``kernels.mark_hidden``) is passed over.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from viewsel.adapt import kernels
from viewsel.adapt.intrusions import Intrusion


def group_balls(targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each group's ball: centre (K, G, 3) and reach (K, G), the farthest of its points from the centre."""
    pts = np.asarray(targets, dtype=np.float64)
    centre = pts.mean(axis=2)
    return centre, np.linalg.norm(pts - centre[:, :, None], axis=3).max(axis=2)


def hidden_groups(intrusions: Sequence[Intrusion], origins: np.ndarray, targets: np.ndarray, t: np.ndarray,
                  states: np.ndarray, epsilon: float, floor_z: float = 0.0, want=None, balls=None) -> np.ndarray:
    """(C, S, G, Q) bool: target q of group g at state ``states[s]`` hidden from camera c by an active intrusion.

    origins : (C, 3) camera centres; targets : (K, G, Q, 3) world points of every state (only ``states`` are
    read); t : (K,) the trajectory's times (the intrusions' windows); states : (S,) state indices;
    epsilon : metres; floor_z : where people stand; want : optional (C, S, G) bool, the pairs worth asking
    about (a camera that sees none of a group's points there loses nothing to an intrusion); the others are
    answered False; balls : optional ``group_balls(targets)`` of every state, computed once by the caller.
    """
    origins = np.ascontiguousarray(np.asarray(origins, dtype=np.float64).reshape(-1, 3))
    states = np.asarray(states, dtype=np.int64).reshape(-1)
    C, (G, Q) = len(origins), targets.shape[1:3]
    out = np.zeros((C, len(states), G, Q), dtype=bool)
    if not C or not G or not Q or not intrusions:
        return out
    centre, reach = balls if balls is not None else group_balls(np.asarray(targets)[states])
    if balls is not None:
        centre, reach = centre[states], reach[states]                              # (S, G, 3), (S, G)
    for intrusion in intrusions:
        first, last = intrusion.window(t)
        on = np.flatnonzero((states >= first) & (states <= last))
        if not len(on):
            continue
        # the (camera, state, group) pairs while it is there, each tested in the compiled pass
        if want is None:
            cs, s_on, gs = (x.reshape(-1) for x in np.meshgrid(np.arange(C), np.arange(len(on)), np.arange(G),
                                                               indexing="ij"))
        else:
            cs, s_on, gs = np.nonzero(np.asarray(want, dtype=bool)[:, on])
        if not len(cs):
            continue
        kind, rows, cloud = intrusion.shape_rows(states[on], t, floor_z)
        pts = np.ascontiguousarray(np.asarray(targets, dtype=np.float64)[states[on]])   # (S', G, Q, 3)
        kernels.mark_hidden(origins, pts, np.ascontiguousarray(centre[on]), np.ascontiguousarray(reach[on]),
                            cs.astype(np.int64), s_on.astype(np.int64), gs.astype(np.int64), kind, rows, cloud,
                            float(epsilon), out, on.astype(np.int64))
    return out


GROUP = 16
"""Target points per group of the quick test (a kd-split of the element's points, fixed in its own frame)."""


def point_groups(points: np.ndarray, size: int = GROUP) -> np.ndarray:
    """(G, Q) int: the points (P, 3) split in halves along their longest side until no part holds more than
    ``size``, each part's row padded with its own first point (a repeat answers the same)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    parts, todo = [], [np.arange(len(points))]
    while todo:
        idx = todo.pop()
        if len(idx) <= size:
            parts.append(idx)
            continue
        axis = int(np.argmax(np.ptp(points[idx], axis=0)))
        order = idx[np.argsort(points[idx, axis], kind="stable")]
        todo += [order[len(order) // 2:], order[:len(order) // 2]]
    Q = max((len(i) for i in parts), default=0)
    return np.array([np.concatenate([i, np.full(Q - len(i), i[0])]) for i in parts], dtype=np.int64).reshape(-1, Q)


def hidden_by(intrusions: Sequence[Intrusion], cam2world: np.ndarray, points: np.ndarray, t: np.ndarray,
              epsilon: float, floor_z: float = 0.0, states=None, visible=None, grouped=None) -> np.ndarray:
    """(C, S, P) bool: target point p of state ``states[s]`` (default: every state) hidden from camera c by some
    intrusion active then. cam2world : (C, 4, 4); points : (K, P, 3) the target points in world at every state,
    grouped for the quick test by where they lie at the first state (``point_groups``: a rigid element's
    points keep their groups at every state). visible : optional (C, S, P) bool, the masks the answer will be
    taken from: only points seen there are asked about. grouped : optional ``point_groups`` of the points and
    ``group_balls`` of ``points[:, groups]``, (groups, grouped points, balls), computed once by the caller.""" 
    cam2world = np.asarray(cam2world, dtype=np.float64).reshape(-1, 4, 4)
    points = np.asarray(points, dtype=np.float64)
    K, P = points.shape[:2]
    states = np.arange(K) if states is None else np.asarray(states, dtype=np.int64)
    out = np.zeros((len(cam2world), len(states), P), dtype=bool)
    if not P or not len(states) or not intrusions:
        return out
    groups, targets, balls = grouped if grouped is not None else (lambda g: (g, points[:, g], None))(
        point_groups(points[states[0]]))
    want = None if visible is None else np.asarray(visible, dtype=bool)[:, :, groups].any(axis=3)
    hidden = hidden_groups(intrusions, cam2world[:, :3, 3], targets, t, states, epsilon, floor_z, want, balls)
    C, S, G, Q = hidden.shape
    # a padded column repeats a point of its own group, whose answer it shares: plain assignment will do
    out[:, :, groups.reshape(-1)] = hidden.reshape(C, S, G * Q)
    return out


def visible_with(visible: np.ndarray, intrusions: Sequence[Intrusion], cam2world: np.ndarray, points: np.ndarray,
                 t: np.ndarray, epsilon: float, floor_z: float = 0.0) -> np.ndarray:
    """The op's masks ``visible`` (C, K, P) with what the intrusions hide taken away (``hidden_by``)."""
    visible = np.asarray(visible, dtype=bool)
    return visible & ~hidden_by(intrusions, cam2world, points, t, epsilon, floor_z, visible=visible)


def robots_collide(intrusions: Sequence[Intrusion], base: np.ndarray, arm: np.ndarray, model_of: np.ndarray,
                   fleet_models: Sequence, floor_z: float, states: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(M,) bool: the supervising robot standing at pose m (base (M, 3) x, y, yaw; arm (M, J); model_of (M,) its
    model's index into ``fleet_models``) meets an intrusion at one of ``states`` while it is there: a ground
    robot's bounding cylinder (``radius``, ``floor_clearance`` .. ``height``, as filter's), a drone's body sphere
    taken as a cylinder of its radius around its body centre."""
    base = np.asarray(base, dtype=np.float64).reshape(-1, 3)
    hit = np.zeros(len(base), dtype=bool)
    for m in fleet_models:
        mine = np.flatnonzero(np.asarray(model_of) == m.index)
        if not len(mine):
            continue
        for i in intrusions:
            if m.aerial:
                z = floor_z + np.asarray(arm)[mine, 0]
                for lo in np.unique(z):
                    at = mine[z == lo]
                    hit[at] |= i.collides(base[at, :2], m.body_radius, lo - m.body_radius, lo + m.body_radius,
                                          states, t, floor_z)
            else:
                hit[mine] |= i.collides(base[mine, :2], m.radius, floor_z + m.floor_clearance, floor_z + m.height,
                                        states, t, floor_z)
    return hit


def envelope_hidden(intrusions: Sequence[Intrusion], cam2world: np.ndarray, envelope: np.ndarray, in_view: np.ndarray,
                    t: np.ndarray, states: np.ndarray, epsilon: float, floor_z: float = 0.0) -> np.ndarray:
    """(C, S, L, 8) bool: the corners of G(s) (``envelope`` (K, L, 8, 3), Eq. 1) that camera c has in view at
    ``states[s]`` (``in_view`` (C, S, L, 8), Eq. 2) and an intrusion hides from it: what leaves its coverage."""
    origins = np.asarray(cam2world, dtype=np.float64).reshape(-1, 4, 4)[:, :3, 3]
    in_view = np.asarray(in_view, dtype=bool)
    return in_view & hidden_groups(intrusions, origins, envelope, t, states, epsilon, floor_z,
                                   want=in_view.any(axis=3))
