"""A TF buffer over a whole recording: chains frames and interpolates in time.

TF is a tree: every frame has one parent. A lookup walks from both frames up to their
common ancestor and composes the edges on the way. Dynamic edges are interpolated
between their two neighbouring samples (linear in translation, slerp in rotation). A time
outside an edge's recorded range, or inside a gap longer than ``max_gap_s``, is a miss
with the reason, never an extrapolation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from catviz.geometry.transforms import inv_T, matrix_to_quat, quat_to_matrix, slerp
from catviz.io.messages import StampedTransform

NS_PER_S = 1e9


class TfMiss(LookupError):
    """A transform that the buffer cannot give at the asked time; the message says why."""


@dataclass
class _Edge:
    """T_parent_child over time. Static edges hold one sample and ignore time."""

    parent: str
    static: bool
    stamps: list[int] = field(default_factory=list)
    trans: list[np.ndarray] = field(default_factory=list)
    quats: list[np.ndarray] = field(default_factory=list)
    # Filled by TfBuffer.freeze(): sorted arrays for vectorised lookups.
    t_arr: np.ndarray | None = None
    p_arr: np.ndarray | None = None
    q_arr: np.ndarray | None = None


@dataclass(frozen=True)
class LookupResult:
    """Transforms at N times: ``T`` (N, 4, 4), ``ok`` (N,) bool, and why the first miss missed."""

    T: np.ndarray
    ok: np.ndarray
    reason: str = ""


class TfBuffer:
    """Holds every /tf, /tf_static and pose sample of a recording for random-access lookups."""

    def __init__(self, max_gap_s: float = 0.5) -> None:
        self.max_gap_ns = int(max_gap_s * NS_PER_S)
        self._edges: dict[str, _Edge] = {}  # keyed by child frame
        self.conflicts: list[str] = []
        self._frozen = False
        self._static_cache: dict[tuple[str, str], np.ndarray] = {}  # chains of static edges

    # ------------------------------------------------------------------ filling

    def add(self, st: StampedTransform, static: bool = False) -> None:
        """Add one sample of T_parent_child."""
        edge = self._edges.get(st.child)
        if edge is None:
            edge = self._edges[st.child] = _Edge(parent=st.parent, static=static)
        elif edge.parent != st.parent:
            # Two parents for one frame breaks the tree; keep the first, report the rest.
            note = f"frame {st.child!r} has parents {edge.parent!r} and {st.parent!r}"
            if note not in self.conflicts:
                self.conflicts.append(note)
            return
        if edge.static:
            # /tf_static is latched and may be re-published: the last sample wins.
            edge.stamps, edge.trans, edge.quats = (
                [st.stamp_ns],
                [st.T[:3, 3]],
                [matrix_to_quat(st.T[:3, :3])],
            )
        else:
            edge.stamps.append(st.stamp_ns)
            edge.trans.append(st.T[:3, 3].copy())
            edge.quats.append(matrix_to_quat(st.T[:3, :3]))
        self._frozen = False

    def has_edge(self, parent: str, child: str) -> bool:
        edge = self._edges.get(child)
        return edge is not None and edge.parent == parent

    def is_dynamic(self, child: str) -> bool:
        edge = self._edges.get(child)
        return edge is not None and not edge.static

    def frames(self) -> set[str]:
        """Every frame name the buffer knows."""
        return set(self._edges) | {e.parent for e in self._edges.values()}

    def freeze(self) -> None:
        """Sort samples into arrays; called lazily before the first lookup."""
        self._static_cache.clear()
        for child, edge in self._edges.items():
            order = np.argsort(np.asarray(edge.stamps, dtype=np.int64), kind="stable")
            t = np.asarray(edge.stamps, dtype=np.int64)[order]
            # Two samples with one stamp and two poses would be interpolated into a
            # zig-zag: keep the one recorded last (the stable sort keeps bag order).
            last = np.append(t[1:] != t[:-1], True) | edge.static  # static: one pose anyway
            if not last.all():
                note = (
                    f"{edge.parent}->{child}: {int((~last).sum())} samples share a stamp with "
                    "a later one; the later one is kept"
                )
                if note not in self.conflicts:
                    self.conflicts.append(note)
            order = order[last]
            edge.t_arr = t[last]
            edge.p_arr = np.asarray(edge.trans, dtype=np.float64).reshape(-1, 3)[order]
            q = np.asarray(edge.quats, dtype=np.float64).reshape(-1, 4)[order]
            # Make consecutive quaternions share a hemisphere so slerp takes the short way.
            for i in range(1, len(q)):
                if np.dot(q[i - 1], q[i]) < 0:
                    q[i] = -q[i]
            edge.q_arr = q
        self._frozen = True

    def samples(self, child: str) -> np.ndarray:
        """Sorted sample stamps (ns) of the edge ending at ``child``."""
        if not self._frozen:
            self.freeze()
        edge = self._edges.get(child)
        return np.empty(0, np.int64) if edge is None else edge.t_arr  # type: ignore[return-value]

    # ------------------------------------------------------------------ lookups

    def _chain(self, frame: str) -> list[str]:
        """Frames from ``frame`` up to its root, inclusive."""
        chain = [frame]
        seen = {frame}
        while chain[-1] in self._edges:
            parent = self._edges[chain[-1]].parent
            if parent in seen:  # a cycle: stop rather than loop forever
                break
            chain.append(parent)
            seen.add(parent)
        return chain

    def _edge_at(self, child: str, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, str]:
        """T_parent_child at each time: (N, 4, 4), ok mask (N,), first-miss reason."""
        edge = self._edges[child]
        n = len(times)
        t, p, q = edge.t_arr, edge.p_arr, edge.q_arr
        assert t is not None and p is not None and q is not None
        T = np.tile(np.eye(4), (n, 1, 1))
        if edge.static:
            T[:, :3, :3] = quat_to_matrix(q[0])
            T[:, :3, 3] = p[0]
            return T, np.ones(n, bool), ""
        hi = np.searchsorted(t, times, side="left")
        exact = (hi < len(t)) & (t[np.minimum(hi, len(t) - 1)] == times)
        inside = (times >= t[0]) & (times <= t[-1])
        lo = np.clip(hi - 1, 0, len(t) - 1)
        hi = np.clip(hi, 0, len(t) - 1)
        lo = np.where(exact, hi, lo)
        gap = t[hi] - t[lo]
        ok = inside & (gap <= self.max_gap_ns)
        reason = ""
        if not ok.all():
            i = int(np.argmin(ok))
            ts = times[i] / NS_PER_S
            if not inside[i]:
                reason = (
                    f"{edge.parent}->{child} has no data at t={ts:.3f} s "
                    f"(recorded {t[0] / NS_PER_S:.3f}..{t[-1] / NS_PER_S:.3f} s)"
                )
            else:
                reason = (
                    f"{edge.parent}->{child} has a gap of {gap[i] / NS_PER_S:.2f} s at "
                    f"t={ts:.3f} s (max_gap {self.max_gap_ns / NS_PER_S:.2f} s)"
                )
        span = np.where(gap > 0, gap, 1)
        u = np.clip((times - t[lo]) / span, 0.0, 1.0)
        T[:, :3, 3] = p[lo] + (p[hi] - p[lo]) * u[:, None]
        T[:, :3, :3] = quat_to_matrix(slerp(q[lo], q[hi], u))
        return T, ok, reason

    def lookup_many(self, target: str, source: str, times_ns: np.ndarray) -> LookupResult:
        """T_target_source at each of ``times_ns``: the pose of ``source`` in ``target``."""
        if not self._frozen:
            self.freeze()
        times = np.asarray(times_ns, dtype=np.int64).ravel()
        n = len(times)
        if target == source:
            return LookupResult(np.tile(np.eye(4), (n, 1, 1)), np.ones(n, bool))
        cached = self._static_cache.get((target, source))
        if cached is not None:  # e.g. base_link -> camera, looked up for every frame
            return LookupResult(np.broadcast_to(cached, (n, 4, 4)).copy(), np.ones(n, bool))
        up_src, up_tgt = self._chain(source), self._chain(target)
        common = next((f for f in up_src if f in set(up_tgt)), None)
        if common is None:
            known = ", ".join(sorted(self.frames())) or "none"
            missing = [f for f in (target, source) if f not in self.frames()]
            why = f"unknown frame {missing[0]!r}" if missing else "frames are not connected"
            reason = f"no TF path {target} -> {source}: {why} (known frames: {known})"
            return LookupResult(np.tile(np.eye(4), (n, 1, 1)), np.zeros(n, bool), reason)

        ok = np.ones(n, bool)
        reasons: list[str] = []

        def compose(chain: list[str]) -> np.ndarray:
            """T_common_frame for the first frame of ``chain``."""
            nonlocal ok
            T = np.tile(np.eye(4), (n, 1, 1))
            for child in chain[: chain.index(common)]:
                T_edge, ok_edge, why = self._edge_at(child, times)
                T = T_edge @ T
                ok &= ok_edge
                if why:
                    reasons.append(why)
            return T

        T_common_source = compose(up_src)
        T_common_target = compose(up_tgt)
        T = inv_T(T_common_target) @ T_common_source
        path = up_src[: up_src.index(common)] + up_tgt[: up_tgt.index(common)]
        if n and all(self._edges[f].static for f in path):
            self._static_cache[(target, source)] = T[0].copy()
        return LookupResult(T, ok, reasons[0] if reasons else "")

    def lookup(self, target: str, source: str, t_ns: int) -> np.ndarray:
        """T_target_source at one time; raises TfMiss with the reason when it cannot."""
        res = self.lookup_many(target, source, np.array([t_ns]))
        if not res.ok[0]:
            raise TfMiss(res.reason)
        return res.T[0]
