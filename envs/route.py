"""Route geometry for the navigation task: progress along a polyline and cross-track error.

A route is the scenario's waypoint polyline P_0 ... P_{M-1}. The progress of a point p is the
arc length s of its projection on the route; the cross-track error is its distance to that
projection. Routes of several loops cross themselves, so the projection is searched only on the
segments a short arc length ahead of the current one (:class:`RouteTracker`): a car that crosses
an earlier part of the route is not teleported along it.
"""

from __future__ import annotations

import math

import numpy as np


class Route:
    """A polyline route with its cumulative arc length.

    Parameters
    ----------
    waypoints : array (M, 2), M >= 1 (m). Repeated consecutive points are dropped.
    """

    def __init__(self, waypoints):
        wp = np.asarray(waypoints, dtype=float)
        if wp.ndim != 2 or wp.shape[1] != 2 or wp.shape[0] < 1 or not np.all(np.isfinite(wp)):
            raise ValueError(f"route waypoints must be a finite (M, 2) array with M >= 1, got shape {wp.shape}")
        keep = np.ones(len(wp), dtype=bool)
        keep[1:] = np.any(np.diff(wp, axis=0) != 0.0, axis=1)
        self.waypoints = wp[keep].copy()
        seg = np.diff(self.waypoints, axis=0)
        self.seg_len = np.hypot(seg[:, 0], seg[:, 1])
        self.cum = np.concatenate([[0.0], np.cumsum(self.seg_len)])

    @property
    def length(self) -> float:
        """Total arc length (m)."""
        return float(self.cum[-1])

    @property
    def goal(self) -> np.ndarray:
        return self.waypoints[-1].copy()

    def truncated(self, length_m: float) -> "Route":
        """The first ``length_m`` metres of the route (the last point interpolated)."""
        if not (math.isfinite(length_m) and length_m > 0):
            raise ValueError(f"route_length_m must be a finite number > 0, got {length_m!r}")
        if length_m >= self.length:
            return Route(self.waypoints)
        j = int(np.searchsorted(self.cum, length_m, side="right")) - 1
        t = (length_m - self.cum[j]) / self.seg_len[j]
        end = self.waypoints[j] + t * (self.waypoints[j + 1] - self.waypoints[j])
        return Route(np.vstack([self.waypoints[: j + 1], end]))

    def point_at(self, s: float) -> np.ndarray:
        """The route point at arc length ``s`` (clipped to [0, length])."""
        if len(self.seg_len) == 0:
            return self.waypoints[0].copy()
        s = min(max(float(s), 0.0), self.length)
        j = min(int(np.searchsorted(self.cum, s, side="right")) - 1, len(self.seg_len) - 1)
        t = (s - self.cum[j]) / self.seg_len[j]
        return self.waypoints[j] + t * (self.waypoints[j + 1] - self.waypoints[j])

    def project(self, xy, first: int = 0, last: int | None = None):
        """Nearest projection of ``xy`` on segments ``first .. last`` (inclusive).

        Returns (segment index, arc length s, distance). A one-point route projects on its point.
        """
        if len(self.seg_len) and last is not None and last - first < 32:
            return self._project_few(float(xy[0]), float(xy[1]), first, min(last, len(self.seg_len) - 1))
        p = np.asarray(xy, dtype=float)[:2]
        if len(self.seg_len) == 0:
            return 0, 0.0, float(np.hypot(*(p - self.waypoints[0])))
        last = len(self.seg_len) - 1 if last is None else min(last, len(self.seg_len) - 1)
        a = self.waypoints[first:last + 1]
        d = self.waypoints[first + 1:last + 2] - a
        L = self.seg_len[first:last + 1]
        t = np.clip(np.einsum("ij,ij->i", p - a, d) / (L * L), 0.0, 1.0)
        foot = a + t[:, None] * d
        dist = np.hypot(foot[:, 0] - p[0], foot[:, 1] - p[1])
        i = int(np.argmin(dist))
        return first + i, float(self.cum[first + i] + t[i] * L[i]), float(dist[i])


    def _project_few(self, px: float, py: float, first: int, last: int):
        if not hasattr(self, "_pts"):
            self._pts = [(float(x), float(y)) for x, y in self.waypoints]
            self._cum = [float(c) for c in self.cum]
            self._len = [float(v) for v in self.seg_len]
        pts, best = self._pts, None
        for j in range(first, last + 1):
            (ax, ay), (bx, by) = pts[j], pts[j + 1]
            dx, dy, L = bx - ax, by - ay, self._len[j]
            t = ((px - ax) * dx + (py - ay) * dy) / (L * L)
            t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
            d = math.hypot(ax + t * dx - px, ay + t * dy - py)
            if best is None or d < best[2]:
                best = (j, self._cum[j] + t * L, d)
        return best


class RouteTracker:
    """Progress along a route, followed step by step without jumping between crossing parts.

    At each :meth:`update` the position is projected on the segments from the current one to
    those starting within ``lookahead_m`` of arc length ahead; the nearest projection wins.
    Progress can decrease (driving backwards along a segment), which a reward built on it
    penalises.

    Parameters
    ----------
    route : the :class:`Route`.
    lookahead_m : arc length searched ahead of the current segment (m).
    """

    def __init__(self, route: Route, lookahead_m: float = 15.0):
        self.route = route
        self.lookahead_m = float(lookahead_m)
        self._cum = [float(c) for c in route.cum]
        self.reset()

    def reset(self, xy=None) -> None:
        self.segment = 0
        self.progress_m = 0.0
        self.cross_track_m = 0.0
        if xy is not None:
            self.update(xy)

    def update(self, xy):
        """Project ``xy``; returns (progress_m, cross_track_m)."""
        r = self.route
        if len(r.seg_len):
            s_limit = self._cum[self.segment + 1] + self.lookahead_m
            last = self.segment + 1
            while last < len(self._cum) - 1 and self._cum[last] < s_limit:
                last += 1
            self.segment, self.progress_m, self.cross_track_m = r.project(xy, self.segment, last)
        else:
            _, self.progress_m, self.cross_track_m = r.project(xy)
        return self.progress_m, self.cross_track_m
