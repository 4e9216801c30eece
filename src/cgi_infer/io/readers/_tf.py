"""Parent -> child poses through a TF tree (``/tf`` with ``/tf_static``).

The tree's edges are the (parent, child) pairs seen in the TFMessages. A request
``parent -> child`` follows the unique path between the two frames, inverting the
edges walked against their direction, and composes

    T_a_c = T_a_b T_b_c:  r_ac = r_ab + A(q_ab) r_bc,  q_ac = q_ab q_bc.

Time base: the stamps of the dynamic (``/tf``) edge of the path with the most samples,
clipped to the time span every dynamic edge of the path covers (no extrapolation); the
other dynamic edges are interpolated there (linear position, slerp orientation). Static
edges are constant (their latest value). A path of static edges only gives one pose, at
the latest static stamp.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from cgi_infer.core.arrays import FloatArray, IntArray
from cgi_infer.core.rotations import (
    conjugate_quats_xyzw,
    matrices_from_quats_xyzw,
    multiply_quats_xyzw,
    slerp_quats_xyzw,
)
from cgi_infer.io.errors import RecordingError
from cgi_infer.io.readers._decode import TfEdge, strip_frame
from cgi_infer.io.streams import PoseStream


def _path(edges: dict[tuple[str, str], TfEdge], start: str, goal: str
          ) -> list[tuple[TfEdge, bool]] | None:
    """Edges from ``start`` to ``goal`` with a flag: True = walked parent -> child."""
    nbrs: dict[str, list[tuple[str, TfEdge, bool]]] = {}
    for (p, c), e in edges.items():
        nbrs.setdefault(p, []).append((c, e, True))
        nbrs.setdefault(c, []).append((p, e, False))
    if start not in nbrs or goal not in nbrs:
        return None
    prev: dict[str, tuple[str, TfEdge, bool] | None] = {start: None}
    todo = deque([start])
    while todo:
        f = todo.popleft()
        if f == goal:
            break
        for g, e, fwd in nbrs[f]:
            if g not in prev:
                prev[g] = (f, e, fwd)
                todo.append(g)
    if goal not in prev:
        return None
    out: list[tuple[TfEdge, bool]] = []
    f = goal
    while (step := prev[f]) is not None:
        out.append((step[1], step[2]))
        f = step[0]
    return out[::-1]


def _dedupe(e: TfEdge) -> tuple[IntArray, FloatArray, FloatArray]:
    t, idx = np.unique(e.t_ns, return_index=True)
    return t, e.position[idx], e.quat_xyzw[idx]


def _sample(e: TfEdge, t_ns: IntArray) -> tuple[FloatArray, FloatArray]:
    """Edge transform at ``t_ns`` (inside its span): positions (m, 3), quats (m, 4)."""
    t, pos, quat = _dedupe(e)
    m = t_ns.shape[0]
    if e.static or t.shape[0] == 1:
        return np.repeat(pos[-1:], m, axis=0), np.repeat(quat[-1:], m, axis=0)
    hi = np.clip(np.searchsorted(t, t_ns, side="left"), 1, t.shape[0] - 1)
    lo = hi - 1
    span = (t[hi] - t[lo]).astype(np.float64)
    frac = np.clip((t_ns - t[lo]).astype(np.float64) / span, 0.0, 1.0)
    p = pos[lo] + frac[:, None] * (pos[hi] - pos[lo])
    q = slerp_quats_xyzw(quat[lo], quat[hi], frac)
    return p, q


def compose_tf(edges: dict[tuple[str, str], TfEdge], parent: str, child: str,
               topic: str, path: str) -> PoseStream:
    """The pose of ``child`` in ``parent`` over time, as a :class:`PoseStream`."""
    a, b = strip_frame(parent), strip_frame(child)
    chain = _path(edges, a, b)
    if chain is None or not chain:
        frames = sorted({f for k in edges for f in k})
        raise RecordingError(
            f"{path}: topic {topic}: no TF path {a} -> {b} (frames: {', '.join(frames)})"
        )
    dynamic = [e for e, _ in chain if not e.static]
    if dynamic:
        base = max(dynamic, key=lambda e: e.t_ns.shape[0])
        lo = max(int(e.t_ns.min()) for e in dynamic)
        hi = min(int(e.t_ns.max()) for e in dynamic)
        t_ns = np.unique(base.t_ns)
        t_ns = t_ns[(t_ns >= lo) & (t_ns <= hi)]
        if t_ns.shape[0] == 0:
            raise RecordingError(
                f"{path}: topic {topic}: the TF edges of {a} -> {b} never overlap in time"
            )
    else:
        t_ns = np.array([max(int(e.t_ns.max()) for e, _ in chain)], dtype=np.int64)
    m = t_ns.shape[0]
    r = np.zeros((m, 3))
    q = np.tile(np.array([0.0, 0.0, 0.0, 1.0]), (m, 1))
    for e, forward in chain:
        p_e, q_e = _sample(e, t_ns)
        if not forward:  # invert: q^-1, -A(q^-1) p
            q_e = conjugate_quats_xyzw(q_e)
            p_e = -np.einsum("nij,nj->ni", matrices_from_quats_xyzw(q_e), p_e)
        r = r + np.einsum("nij,nj->ni", matrices_from_quats_xyzw(q), p_e)
        q = multiply_quats_xyzw(q, q_e)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    return PoseStream(topic, t_ns.astype(np.int64), r, q, frame_id=a, child_frame_id=b)
