"""Route geometry for the navigation task: progress along a polyline and cross-track error.

A route is the scenario's waypoint polyline P_0 ... P_{M-1}. The progress of a point p is the
arc length s of its projection on the route; the cross-track error is its distance to that
projection. Routes of several loops cross themselves, so the projection is searched only on the
segments a short arc length ahead of the current one (:class:`RouteTracker`): a car that crosses
an earlier part of the route is not teleported along it.
"""

from __future__ import annotations

import bisect
import math

import numpy as np
from gymnasium.spaces import Box

from lmkf_gym.lmkf.angles import wrap_scalar

#: how much farther than the best projection so far a segment's distance bound must be for
#: :meth:`Route._project_few` to skip the segment (m; the rounding is ~1e-13 m on these routes)
SKIP_MARGIN_M = 1e-6
#: segments per block of :meth:`Route._project_few`'s skip test (a block far enough is skipped
#: by one test instead of one per segment)
BLOCK = 4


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
        # per segment as Python floats for the projection on a few segments (_project_few):
        # start (ax, ay), direction (dx, dy) = end - start, L^2 and L
        pts = [(float(x), float(y)) for x, y in self.waypoints]
        self._cum_f = [float(c) for c in self.cum]
        self._segs = [(ax, ay, bx - ax, by - ay, L * L, L)
                      for ((ax, ay), (bx, by), L) in zip(pts, pts[1:], self.seg_len.tolist())]
        # per segment its midpoint and half length (the bound by which _project_few skips it),
        # and a bound on the coordinates' magnitude (for the rounding margin of that test)
        self._bounds = [(ax + 0.5 * dx, ay + 0.5 * dy, 0.5 * L) for ax, ay, dx, dy, _, L in self._segs]
        # per block of BLOCK consecutive segments (block b: segments BLOCK b ...) a disc holding
        # all of them: centre, and radius max |m_j - centre| + h_j over its segments
        self._blocks = []
        for b in range(0, len(self._bounds), BLOCK):
            part = self._bounds[b:b + BLOCK]
            cx = sum(m[0] for m in part) / len(part)
            cy = sum(m[1] for m in part) / len(part)
            self._blocks.append((cx, cy, max(math.hypot(mx - cx, my - cy) + h for mx, my, h in part)))
        self._extent = float(np.abs(self.waypoints).max() + self.seg_len.max(initial=0.0))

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
        """:meth:`project` on segments ``first .. last`` in plain floats (a handful of them).

        A segment that cannot be nearer than the best one so far is skipped: each of its points
        is at least |p - midpoint| - half length from p, and the test asks this bound to exceed
        the best distance by :data:`SKIP_MARGIN_M` plus 1e-12 of the coordinates' magnitude,
        far more than the rounding of either side (~1e-16 of it). The skipped segment's own
        distance would have been larger than the best, and only a strictly smaller one replaces
        the best: the result is the full loop's, bit for bit. The same test on the disc of a
        whole block of :data:`BLOCK` segments skips them at once (segments far ahead of the car,
        most of the window). A NaN or infinite p or distance fails every skip test, so then
        nothing is skipped.
        """
        segs, bounds = self._segs, self._bounds
        margin = SKIP_MARGIN_M + 1e-12 * (abs(px) + abs(py) + self._extent)
        hypot = math.hypot
        ax, ay, dx, dy, LL, _ = segs[first]
        t = ((px - ax) * dx + (py - ay) * dy) / LL
        t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
        best_j, best_t, best_d = first, t, hypot(ax + t * dx - px, ay + t * dy - py)
        blocks = self._blocks
        j = first + 1
        while j <= last:
            if not j % BLOCK and j + BLOCK - 1 <= last:   # a whole block: skipped at once if it can
                cx, cy, rb = blocks[j // BLOCK]
                ex, ey, reach = px - cx, py - cy, best_d + rb + margin
                if ex * ex + ey * ey > reach * reach:
                    j += BLOCK
                    continue
            mx, my, h = bounds[j]
            ex, ey, reach = px - mx, py - my, best_d + h + margin
            if ex * ex + ey * ey <= reach * reach:
                ax, ay, dx, dy, LL, _ = segs[j]
                t = ((px - ax) * dx + (py - ay) * dy) / LL
                t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
                d = hypot(ax + t * dx - px, ay + t * dy - py)
                if d < best_d:
                    best_j, best_t, best_d = j, t, d
            j += 1
        return best_j, self._cum_f[best_j] + best_t * segs[best_j][5], best_d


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
        self._cum = [float(c) for c in route.cum]
        self.lookahead_m = lookahead_m
        self.reset()

    @property
    def lookahead_m(self) -> float:
        return self._lookahead_m

    @lookahead_m.setter
    def lookahead_m(self, value: float) -> None:
        self._lookahead_m = float(value)
        # per current segment f, the last segment searched: the segments starting less than
        # lookahead_m past f's end (the search window of update_xy, computed once per route)
        cum, n = self._cum, len(self._cum)
        self._last = [bisect.bisect_left(cum, cum[f + 1] + self._lookahead_m, f + 1, n - 1)
                      for f in range(n - 1)]

    def reset(self, xy=None) -> None:
        self.segment = 0
        self.progress_m = 0.0
        self.cross_track_m = 0.0
        if xy is not None:
            self.update(xy)

    def update(self, xy):
        """Project ``xy``; returns (progress_m, cross_track_m)."""
        return self.update_xy(float(xy[0]), float(xy[1]))

    def update_xy(self, x: float, y: float):
        """:meth:`update` at the point (x, y) given as Python floats."""
        cum = self._cum
        n = len(cum)
        if n > 1:
            first = self.segment
            last = self._last[first]
            if last - first < 32:
                self.segment, p, e = self.route._project_few(x, y, first, last if last < n - 2 else n - 2)
            else:
                self.segment, p, e = self.route.project((x, y), first, last)
        else:
            _, p, e = self.route.project((x, y))
        self.progress_m, self.cross_track_m = p, e
        return p, e


#: arc lengths ahead of the projection at which :class:`RouteGuide` reports route points (m)
LOOKAHEAD_M = tuple(float(2 * i) for i in range(1, 11))


class WaypointSwitch:
    """Bailey's AT_WAYPOINT rule (``compute_steering`` of ekfslam_v1): the current waypoint
    switches to the next once the position is within ``at_waypoint_m`` of it (at most one switch
    per call); within ``at_goal_m`` of the last one the route is ``done``.

    The one implementation of waypoint switching: the navigation envs' ``waypoint`` key
    (:class:`RouteGuide`) and :class:`agents.WaypointFollower` both use it.
    """

    def __init__(self, waypoints, at_waypoint_m: float = 1.0, at_goal_m: float | None = None):
        for name, value in (("at_waypoint_m", at_waypoint_m), ("at_goal_m", at_goal_m)):
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                      or not (math.isfinite(value) and value > 0)):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        self.at_waypoint_m = float(at_waypoint_m)
        self.at_goal_m = self.at_waypoint_m if at_goal_m is None else float(at_goal_m)
        self.set_waypoints(waypoints)

    def set_waypoints(self, waypoints) -> None:
        self.waypoints = [(float(x), float(y)) for x, y in np.asarray(waypoints, dtype=float)]
        self.reset()

    def reset(self) -> None:
        self.index = 0
        self.done = False

    def update(self, x: float, y: float) -> tuple[float, float]:
        """Apply the rule at position (x, y); returns the current waypoint."""
        wps, last = self.waypoints, len(self.waypoints) - 1
        wx, wy = wps[self.index]
        r = self.at_goal_m if self.index == last else self.at_waypoint_m
        if not self.done and (wx - x) ** 2 + (wy - y) ** 2 < r * r:
            if self.index < last:
                self.index += 1
                wx, wy = wps[self.index]
            else:
                self.done = True
        return wx, wy


class RouteGuide:
    """What a driver reads from the route at a pose: the one place where waypoints are tracked.

    For a pose [x, y, theta] (the true pose in ``LMKF/CarNav-v0``, the estimated one in
    ``LMKF/CarSlamNav-v0``) :meth:`observe` gives, in the vehicle frame of that pose (x forward,
    y left, m; ``R(theta)^T (p - [x, y])``):

    * ``waypoint`` [range m, bearing rad]: the current waypoint, switched by Bailey's rule (the
      next one once the position is within ``at_waypoint_m``, at most one switch a step, the
      last one within ``at_goal_m``); what :class:`agents.WaypointFollower` steers on.
    * ``waypoints`` (10, 2): the route points :data:`LOOKAHEAD_M` (2, 4, ..., 20 m) of arc
      length ahead of the pose's projection on the route (a :class:`RouteTracker`, so a
      self-crossing route does not jump), clipped to the goal.
    * ``goal`` (2,): the last route point.
    * ``route_done`` (1,): 1 once the position has reached the last waypoint.
    """

    def __init__(self, route: Route, at_waypoint_m: float = 1.0, at_goal_m: float | None = None,
                 lookahead_m=LOOKAHEAD_M):
        self.switch = WaypointSwitch(route.waypoints, at_waypoint_m, at_goal_m)
        self.at_waypoint_m, self.at_goal_m = self.switch.at_waypoint_m, self.switch.at_goal_m
        self.lookahead_m = np.asarray(lookahead_m, dtype=float)
        self._lookahead = self.lookahead_m.tolist()
        self._n_ahead = len(self._lookahead)
        self.set_route(route)

    index = property(lambda self: self.switch.index, doc="the current waypoint")
    done = property(lambda self: self.switch.done, doc="the last waypoint was reached")

    @staticmethod
    def spaces(n_lookahead: int = len(LOOKAHEAD_M)) -> dict:
        """The Boxes of the guide's keys (float64)."""
        inf = np.inf
        return {"waypoint": Box(np.array([0.0, -np.pi]), np.array([inf, np.pi]), dtype=np.float64),
                "waypoints": Box(-inf, inf, (n_lookahead, 2), np.float64),
                "goal": Box(-inf, inf, (2,), np.float64),
                "route_done": Box(0.0, 1.0, (1,), np.float64)}

    def set_route(self, route: Route, tracker: RouteTracker | None = None) -> None:
        """Follow ``route``; ``tracker`` (optional) is a :class:`RouteTracker` of the same route
        that the caller updates at the same position (CarNav's reward tracker on the truth):
        then it is read, not updated a second time."""
        self.route = route
        self._shared = tracker is not None
        self.tracker = tracker if tracker is not None else RouteTracker(route)
        self.switch.set_waypoints(route.waypoints)
        self._goal = self.switch.waypoints[-1]
        self._pts = pts = self.switch.waypoints
        self._cum = cum = [float(v) for v in route.cum]
        self._length = route.length
        # per segment: start, end - start, start arc length, arc length (the interpolation's terms)
        self._segs = [(ax, ay, bx - ax, by - ay, c0, c1 - c0)
                      for (ax, ay), (bx, by), c0, c1 in zip(pts, pts[1:], cum, cum[1:])]
        # the end arc length of each segment, inf for the last (the walk's stop: never passed)
        self._ends = cum[1:-1] + [math.inf] if len(cum) > 1 else []
        self.reset()

    def reset(self) -> None:
        self.switch.reset()
        self._started = False
        self._ahead = None

    def observe(self, x: float, y: float, theta: float) -> dict:
        """The guide's keys (fresh arrays) at pose (x, y, theta); advances the switching."""
        wx, wy = self.switch.update(x, y)
        dx, dy = wx - x, wy - y
        c, s = math.cos(theta), math.sin(theta)
        bearing = wrap_scalar(math.atan2(dy, dx) - theta)
        tr = self.tracker
        if self._shared:
            s_here = tr.progress_m
        elif self._started:
            s_here, _ = tr.update_xy(x, y)
        else:
            tr.reset((x, y))
            s_here, self._started = tr.progress_m, True
        segment = tr.segment
        self._ahead = (s_here, segment)  # last_points: the world-frame points, when drawn
        gx, gy = self._goal[0] - x, self._goal[1] - y
        return {
            "waypoint": np.array([math.hypot(dx, dy), bearing]),
            "waypoints": np.array(self._local_ahead(s_here, segment, x, y, c, s)).reshape(self._n_ahead, 2),
            "goal": np.array([c * gx + s * gy, -s * gx + c * gy]),
            "route_done": np.array([1.0 if self.switch.done else 0.0]),
        }

    def _local_ahead(self, s_here: float, segment: int, x: float, y: float, c: float, s: float) -> list:
        """The route points :attr:`lookahead_m` ahead of arc length ``s_here`` (clipped to the
        goal), walking the segments from ``segment``, in the frame of pose (x, y, theta) with
        c, s = cos theta, sin theta: a flat list [x'_1, y'_1, x'_2, ...] (plain floats: a
        handful of points)."""
        L, segs = self._length, self._segs
        last_seg = len(segs) - 1
        if last_seg < 0:
            qx, qy = self._pts[0][0] - x, self._pts[0][1] - y
            return [c * qx + s * qy, -s * qx + c * qy] * len(self._lookahead)
        j, ns, out = min(segment, last_seg), -s, []
        append = out.append
        ends = self._ends   # cum[j + 1], inf for the last segment: the walk stops there
        for a in self._lookahead:
            sa = s_here + a
            if sa > L:
                sa = L
            while ends[j] <= sa:
                j += 1
            ax, ay, ex, ey, c0, seg = segs[j]
            t = (sa - c0) / seg if seg > 0 else 0.0
            qx, qy = ax + t * ex - x, ay + t * ey - y
            append(c * qx + s * qy)
            append(ns * qx + c * qy)
        return out

    @property
    def last_points(self):
        """The route points ahead of the last :meth:`observe` in the world frame (for
        drawing), or None before the first."""
        if self._ahead is None:
            return None
        flat = self._local_ahead(*self._ahead, 0.0, 0.0, 1.0, 0.0)
        return list(zip(flat[0::2], flat[1::2]))
