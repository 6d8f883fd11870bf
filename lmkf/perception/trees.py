"""Tree-trunk extraction from one planar laser scan (pure numpy; live or recorded scans).

A scan is ``n_beams`` ranges rho_i at bearings alpha_i = -fov/2 + i fov/(n_beams - 1)
(0 = forward, positive to the left; the layout of ``envs.sensors.Lidar`` and of the Victoria
Park laser: 361 beams over 180 deg). A range >= ``no_return_m`` means "no return". The
extractor returns, for each trunk-like object, the range and bearing of the fitted circle's
centre and its diameter, with a covariance from the fit; ids are unknown (-1).

Steps (vectorised over the scan and over segments: no Python loop over beams or segments; only
the covariances of the few accepted detections are computed per detection, in Python floats)

1. **Segmentation** at range discontinuities with the adaptive breakpoint detector of Borges &
   Aldon (2004): beams i and i+1 belong to one segment when both have returns and

       |rho_{i+1} - rho_i| <= rho_i sin(d_alpha) / sin(lambda - d_alpha) + margin,

   i.e. the surface between them is seen at less than ``90 deg - lambda`` of incidence. A single
   beam without a return (a dropout) between two continuous returns is bridged (left out of the
   fit, the segment not cut). Two trunks that touch, or overlap in view at a similar range, make
   one segment with a notch: a beam whose range is a local maximum that lies more than
   ``notch_depth_m`` behind the nearest beam on both sides of it within the segment. The
   segment is cut there (the notch beam belongs to neither trunk).
2. **Circle fit** per segment of at least ``min_beams`` returns: the algebraic fit of Kasa (1976)
   (linear least squares on x^2 + y^2 + D x + E y + F = 0, in coordinates centred on the
   segment's mean), then ``gauss_newton_steps`` Gauss-Newton steps on the geometric distances
   d_j = |p_j - c| - R (the maximum-likelihood fit for isotropic point noise; Chernov & Lesort
   2005), Jacobian row [-(p_j - c)^T / |p_j - c|, -1], with R eliminated (variable projection:
   for a centre c the best R is the mean distance, and the step solves a 2x2 system).
3. **Rejection** of segments that are not trunk-like: fewer than ``min_beams`` or more than
   ``max_beams`` returns; touching the edge of the field of view (the trunk may be cut,
   ``reject_fov_edge``); a diameter outside [``min_diameter_m``, ``max_diameter_m``]; an RMS
   geometric residual above ``max_rms_m``; straight: the circle does not explain the points
   significantly better than a line (total least squares), SSR_line - SSR_circle <
   (``curvature_sigmas`` sigma)^2, a likelihood-ratio test with one extra parameter (walls and
   box faces); or a circle whose centre is not behind the points (centre range - nearest beam
   range < R / 2: concave shapes).
4. **Output**: centre range r = |c|, bearing phi = atan2(c_y, c_x), diameter 2R. The covariance
   of (c_x, c_y, R) is s^2 (J^T J)^-1 at the solution, with s^2 the residual variance
   SSR / (n - 3) but at least the beam noise sigma^2 + res^2 / 12 (range noise plus
   quantisation); it is mapped to (r, phi) with the Jacobian of the polar conversion.

References
----------
Borges, G. A., Aldon, M.-J. (2004). Line extraction in 2D range images for mobile robotics.
    Journal of Intelligent and Robotic Systems 40, 267-297 (the adaptive breakpoint detector).
Kasa, I. (1976). A circle fitting procedure and its error analysis. IEEE Transactions on
    Instrumentation and Measurement IM-25(1), 8-14.
Chernov, N., Lesort, C. (2005). Least squares fitting of circles. Journal of Mathematical
    Imaging and Vision 23, 239-252 (geometric fit, Gauss-Newton / Levenberg-Marquardt).
Guivant, J., Nebot, E., Baiker, S. (2000). Autonomous navigation and map building using laser
    range sensors in outdoor applications. Journal of Robotic Systems 17(10), 565-583 (trunks
    as landmarks from the Victoria Park laser).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

_TINY = 1e-12
_INF_BITS = 0x7FF0000000000000  # the bits of the double inf


@dataclass(frozen=True)
class TreeExtractorConfig:
    """Settings of :class:`TreeExtractor` (SI units, radians).

    Attributes
    ----------
    n_beams, fov_rad : scan layout (361 beams over pi by default).
    no_return_m : ranges >= this are "no return" (the lidar's maximum range).
    max_detection_range_m : detections whose centre is farther are not reported.
    sigma_r_m : range noise of one beam (m), used for the breakpoint margin, the straightness
        test and as the floor of the fit's residual variance.
    range_resolution_m : range quantisation of the scan (m; 0 = none); adds res^2 / 12.
    breakpoint_lambda_rad : lambda of the adaptive breakpoint detector (10 deg).
    breakpoint_margin_m : margin added to the breakpoint threshold (m).
    notch_depth_m : depth of a notch that splits a segment into two trunks (m).
    min_beams, max_beams : accepted number of returns of a segment.
    min_diameter_m, max_diameter_m : accepted fitted trunk diameters (m).
    max_rms_m : largest accepted RMS geometric residual of the circle fit (m).
    curvature_sigmas : k of the straightness test: a segment is a trunk only if the circle fit
        lowers the sum of squared residuals of the line fit by more than (k sigma)^2.
    gauss_newton_steps : Gauss-Newton iterations after the algebraic fit.
    reject_fov_edge : drop segments that include the first or the last beam.
    """

    n_beams: int = 361
    fov_rad: float = math.pi
    no_return_m: float = 30.0
    max_detection_range_m: float = 25.0
    sigma_r_m: float = 0.01
    range_resolution_m: float = 0.01
    breakpoint_lambda_rad: float = math.radians(10.0)
    breakpoint_margin_m: float = 0.05
    notch_depth_m: float = 0.05
    min_beams: int = 3
    max_beams: int = 120
    min_diameter_m: float = 0.1
    max_diameter_m: float = 1.2
    max_rms_m: float = 0.04
    curvature_sigmas: float = 3.0
    gauss_newton_steps: int = 2
    reject_fov_edge: bool = True

    def __post_init__(self):
        cls = type(self).__name__
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "reject_fov_edge":
                if not isinstance(v, bool):
                    raise ValueError(f"{cls}.reject_fov_edge must be True or False, got {v!r}")
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{cls}.{f.name} must be a finite number, got {v!r}")
        for name in ("n_beams", "min_beams", "max_beams", "gauss_newton_steps"):
            if int(getattr(self, name)) != getattr(self, name):
                raise ValueError(f"{cls}.{name} must be an integer, got {getattr(self, name)!r}")
        if self.n_beams < 3:
            raise ValueError(f"{cls}.n_beams must be >= 3, got {self.n_beams!r}")
        if not 0 < self.fov_rad <= 2 * math.pi:
            raise ValueError(f"{cls}.fov_rad must be in (0, 2 pi], got {self.fov_rad!r}")
        for name in ("no_return_m", "max_detection_range_m", "max_rms_m", "max_diameter_m"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{cls}.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("sigma_r_m", "range_resolution_m", "breakpoint_margin_m", "notch_depth_m",
                     "min_diameter_m", "curvature_sigmas", "gauss_newton_steps"):
            if getattr(self, name) < 0:
                raise ValueError(f"{cls}.{name} must be >= 0, got {getattr(self, name)!r}")
        d_alpha = self.fov_rad / (self.n_beams - 1)
        if not d_alpha < self.breakpoint_lambda_rad < math.pi / 2:
            raise ValueError(f"{cls}.breakpoint_lambda_rad must be in (beam spacing {d_alpha:.4g}, pi/2), "
                             f"got {self.breakpoint_lambda_rad!r}")
        if self.min_beams < 3:
            raise ValueError(f"{cls}.min_beams must be >= 3 (a circle has 3 parameters), got {self.min_beams!r}")
        if self.max_beams < self.min_beams:
            raise ValueError(f"{cls}.max_beams ({self.max_beams}) must be >= min_beams ({self.min_beams})")
        if self.max_diameter_m <= self.min_diameter_m:
            raise ValueError(f"{cls}.max_diameter_m ({self.max_diameter_m}) must be > min_diameter_m "
                             f"({self.min_diameter_m})")

    @property
    def beam_sigma_m(self) -> float:
        """Standard deviation of one range: noise and quantisation, sqrt(sigma^2 + res^2 / 12)."""
        return math.sqrt(self.sigma_r_m ** 2 + self.range_resolution_m ** 2 / 12.0)

    @classmethod
    def from_noise(cls, noise, *, n_beams: int = 361, fov_rad: float = math.pi, **overrides):
        """Settings matching a :class:`lmkf.noise.NoiseConfig`: its lidar noise, its lidar
        maximum range as "no return" and its landmark range as the detection range."""
        values = dict(n_beams=int(n_beams), fov_rad=float(fov_rad), no_return_m=noise.lidar_max_range_m,
                      max_detection_range_m=noise.max_range_m, sigma_r_m=noise.lidar_sigma_r_m,
                      range_resolution_m=noise.lidar_range_resolution_m)
        values.update(overrides)
        return cls(**values)

    def replace(self, **changes) -> "TreeExtractorConfig":
        return dataclasses.replace(self, **changes)


class TreeDetections:
    """The trunks found in one scan, sorted by range (arrays of length n).

    Attributes: ``ranges`` (m, to the fitted centre), ``bearings`` (rad), ``diameters`` (m),
    ``covs`` (n, 2, 2) covariance of (range, bearing), ``diameter_vars`` (m^2), ``n_beams``
    (returns in the fit), ``rms_m`` (RMS geometric residual), ``first_beam``/``last_beam``
    (beam indices of the segment), ``ids`` (all -1: unknown).
    """

    __slots__ = ("ranges", "bearings", "diameters", "covs", "diameter_vars", "n_beams", "rms_m",
                 "first_beam", "last_beam", "ids")

    def __init__(self, *, ranges, bearings, diameters, covs, diameter_vars, n_beams, rms_m, first_beam,
                 last_beam, ids):
        self.ranges, self.bearings, self.diameters, self.covs = ranges, bearings, diameters, covs
        self.diameter_vars, self.n_beams, self.rms_m = diameter_vars, n_beams, rms_m
        self.first_beam, self.last_beam, self.ids = first_beam, last_beam, ids

    def __len__(self) -> int:
        return int(self.ranges.shape[0])

    def __repr__(self) -> str:
        return f"TreeDetections(n={len(self)}, ranges={np.round(self.ranges, 2).tolist()})"

    @classmethod
    def empty(cls) -> "TreeDetections":
        z = np.zeros(0)
        zi = np.zeros(0, dtype=np.int64)
        return cls(ranges=z, bearings=z.copy(), diameters=z.copy(), covs=np.zeros((0, 2, 2)),
                   diameter_vars=z.copy(), n_beams=zi, rms_m=z.copy(), first_beam=zi.copy(),
                   last_beam=zi.copy(), ids=zi.copy())


def _const(value, dtype=float) -> np.ndarray:
    """A 0-d array: numpy takes it faster than a Python number as an operand (same value)."""
    return np.array(value, dtype=dtype)


_HALF, _TWO, _FOUR, _ZERO, _ONE, _TINY_0D = (_const(v) for v in (0.5, 2.0, 4.0, 0.0, 1.0, _TINY))
_INT_1, _INT_2 = (_const(v, np.int64) for v in (1, 2))


class TreeExtractor:
    """Callable scan -> :class:`TreeDetections` (see the module docstring for the method).

    A scan has a few dozen returns, so the time is the overhead of the numpy calls rather than
    arithmetic: the extractor works on the returns only, in as few calls as it can.
    """

    def __init__(self, config: TreeExtractorConfig | None = None):
        c = TreeExtractorConfig() if config is None else config
        if not isinstance(c, TreeExtractorConfig):
            raise ValueError(f"config must be a TreeExtractorConfig, got {type(c).__name__}")
        self.config = c
        n = int(c.n_beams)
        self.angles = np.linspace(-0.5 * c.fov_rad, 0.5 * c.fov_rad, n)
        self._cos, self._sin = np.cos(self.angles), np.sin(self.angles)
        d_alpha = c.fov_rad / (n - 1)
        self._gain = _const(math.sin(d_alpha) / math.sin(c.breakpoint_lambda_rad - d_alpha))
        self._sigma = c.beam_sigma_m
        self._big = _const(2.0 * c.no_return_m + 1.0)
        self._seg_ids = np.arange(n)
        counts = np.arange(n + 1)
        self._count_ok = (counts >= c.min_beams) & (counts <= c.max_beams)   # by number of returns
        self._dof = np.maximum(counts - 3.0, 1.0)   # n - 3, at least 1 (n = 3 fits exactly: SSR = 0)
        self._minus_one = np.full(n, -1, dtype=np.int64)
        self._no_return, self._margin, self._notch_depth, self._min_curvature, self._sigma2 = (
            _const(v) for v in (c.no_return_m, c.breakpoint_margin_m, c.notch_depth_m,
                                (c.curvature_sigmas * self._sigma) ** 2, self._sigma ** 2))
        self._min_d, self._max_d, self._max_rms, self._max_range = (
            _const(v) for v in (c.min_diameter_m, c.max_diameter_m, c.max_rms_m, c.max_detection_range_m))

    # -- input ----------------------------------------------------------------------------
    def _check(self, scan) -> np.ndarray:
        rho = np.asarray(scan, dtype=float)
        n = self.config.n_beams
        if rho.shape != (n,):
            raise ValueError(f"scan must be {n} ranges (TreeExtractorConfig.n_beams), got shape {rho.shape}")
        # read as unsigned integers, the doubles with the sign bit set (negative, -0.0, some NaNs),
        # inf and NaN are all >= the bits of inf: one reduction clears the usual scan
        if np.maximum.reduce(rho.view(np.uint64)) < _INF_BITS:
            return rho
        bad = ~np.isfinite(rho)
        if bad.any():
            raise ValueError(f"scan has NaN or inf ranges at beams {np.flatnonzero(bad)[:10].tolist()}")
        if (rho < 0).any():
            raise ValueError(f"scan has negative ranges at beams {np.flatnonzero(rho < 0)[:10].tolist()}")
        return rho

    # -- extraction -----------------------------------------------------------------------
    def __call__(self, scan) -> TreeDetections:
        c = self.config
        rho = self._check(scan)
        beam = (rho < self._no_return).nonzero()[0]   # the returns
        if beam.shape[0] < c.min_beams:
            return TreeDetections.empty()
        r = rho[beam]
        first, count = self._segments(r, beam)
        cand = self._count_ok[count]
        if c.reject_fov_edge:
            cand[0] &= beam[0] > 0
            cand[-1] &= beam[-1] < rho.shape[0] - 1
        k = cand.nonzero()[0]
        if k.shape[0] == 0:
            return TreeDetections.empty()
        fit = cand.repeat(count)
        first, count = first[k], count[k]
        return self._fit(r[fit], beam[fit], beam[first], beam[first + count - 1], count)

    def _segments(self, r, beam):
        """Segments of the returns (ranges ``r`` at beams ``beam``): the index of the first return
        of each and its number of returns; a notch beam is a segment of its own.

        Returns j and j+1 are linked when they are neighbours with |r_{j+1} - r_j| <= t_j, the
        breakpoint threshold t_j = r_j sin(d_alpha) / sin(lambda - d_alpha) + margin, or one beam
        without a return apart (a bridged dropout) with |r_{j+1} - r_j| <= 2 t_j.
        """
        step = beam[1:] - beam[:-1]
        dr = r[1:] - r[:-1]
        adr = np.abs(dr)
        t = r[:-1] * self._gain + self._margin
        link = adjacent = (adr <= t) & (step == _INT_1)
        bridge = step == _INT_2
        if np.count_nonzero(bridge):
            link = adjacent | (bridge & (adr <= _TWO * t))
        notch = self._notches(r, beam, link, adjacent, step, dr)
        if notch is not None:
            link[:-1] &= ~notch
            link[1:] &= ~notch
        cut = np.empty(r.shape[0] + 1, dtype=bool)
        cut[0] = cut[-1] = True
        np.logical_not(link, out=cut[1:-1])
        edges = cut.nonzero()[0]
        return edges[:-1], edges[1:] - edges[:-1]

    def _notches(self, r, beam, link, adjacent, step, dr):
        """Which of the returns 1 .. n-2 are notches between two trunks in one segment (see the
        module docstring; ``adjacent``: linked neighbours); None if none is."""
        inner = (adjacent & (dr >= _ZERO))[:-1] & (adjacent & (dr <= _ZERO))[1:]   # linked local maxima
        if not np.count_nonzero(inner):
            return None
        # minimum of the segment's ranges before / after each return: running minima over the
        # scan, kept in the segment by an offset big * (its label, counted over all the beams
        # as beam index minus the links before it; a bridged dropout is two links)
        lab = beam.copy()
        lab[1:] -= np.add.accumulate(link * step)
        off = lab * self._big
        before = np.minimum.accumulate(r - off) + off
        after = np.minimum.accumulate((r + off)[::-1])[::-1] - off
        h = self._notch_depth
        notch = inner & (r[1:-1] - before[1:-1] > h) & (r[1:-1] - after[1:-1] > h)
        return notch if np.count_nonzero(notch) else None

    def _fit(self, r, beams, s_idx, e_idx, counts) -> TreeDetections:
        """Circle fits of the candidate segments (their returns ``r`` at ``beams``, contiguous
        per segment, ``counts`` of them) and the detections that pass the tests."""
        S = counts.shape[0]
        offsets = np.add.accumulate(counts) - counts
        seg = self._seg_ids[:S].repeat(counts)
        nf = counts.astype(float)
        x = r * self._cos[beams]
        y = r * self._sin[beams]
        mx = np.add.reduceat(x, offsets) / nf
        my = np.add.reduceat(y, offsets) / nf
        u = x - mx[seg]                                          # centred coordinates
        v = y - my[seg]
        W = np.empty((7, u.shape[0]))
        uu = np.multiply(u, u, out=W[0])
        np.multiply(u, v, out=W[1])
        vv = np.multiply(v, v, out=W[2])
        z = uu + vv
        np.multiply(u, z, out=W[3])
        np.multiply(v, z, out=W[4])
        Suu, Suv, Svv, Suz, Svz = np.add.reduceat(W[:5], offsets, axis=1)
        # line fit (total least squares): the smallest eigenvalue of the scatter matrix
        tr, det2 = Suu + Svv, Suu * Svv - Suv * Suv
        ssr_line = _HALF * (tr - np.sqrt(np.maximum(tr * tr - _FOUR * det2, _ZERO)))
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            # Kasa: [Suu Suv; Suv Svv] [D; E] = -[Suz; Svz], F = -Sz / n; centre (-D/2, -E/2)
            a = _HALF * (Svv * Suz - Suv * Svz) / det2
            b = _HALF * (Suu * Svz - Suv * Suz) / det2
            ok = np.isfinite(a) & np.isfinite(b)
            if np.count_nonzero(ok) < S:
                a[~ok] = 0.0
                b[~ok] = 1.0
            a, b, Axx, Axy, Ayy, detA, ex, ey = self._gauss_newton(u, v, a, b, W, seg, offsets, nf)
            # R and the residuals at the final centre
            dist = np.hypot(u - a[seg], v - b[seg])
            R = np.add.reduceat(dist, offsets) / nf
            res = dist - R[seg]
            SSR = np.add.reduceat(res * res, offsets)
            # covariance of (a, b, R): the inverse of the full J^T J = [[A + n e e^T, n e], [n e^T, n]]
            # by its Schur complement A: cov(a, b) = A^-1, var R = 1/n + e^T A^-1 e
            iaa, iab, ibb = Ayy / detA, -Axy / detA, Axx / detA
            iRR = _ONE / nf + ex * ex * iaa + _TWO * ex * ey * iab + ey * ey * ibb
        rms = np.sqrt(SSR / nf)
        A, B = a + mx, b + my  # centre in the sensor frame
        rc = np.hypot(A, B)
        # the tests of step 3 (a NaN or inf R or rc fails the diameter or the range test)
        D = _TWO * R
        ok &= (detA > _TINY_0D) & np.isfinite(iRR) & (D >= self._min_d) & (D <= self._max_d)
        ok &= (rms <= self._max_rms) & (ssr_line - SSR > self._min_curvature)
        ok &= (rc - np.minimum.reduceat(r, offsets) >= _HALF * R) & (rc <= self._max_range)
        k = ok.nonzero()[0]
        if k.shape[0] == 0:
            return TreeDetections.empty()
        k = k[rc[k].argsort(kind="stable")]                      # by range
        A, B, rc = A[k], B[k], rc[k]
        s2 = np.maximum(SSR[k] / self._dof[counts[k]], self._sigma2)
        return TreeDetections(
            ranges=rc, bearings=np.arctan2(B, A), diameters=D[k],
            covs=self._polar_cov(A, B, rc, s2 * iaa[k], s2 * iab[k], s2 * ibb[k]),
            diameter_vars=_FOUR * (s2 * iRR[k]), n_beams=counts[k], rms_m=rms[k], first_beam=s_idx[k],
            last_beam=e_idx[k], ids=self._minus_one[:k.shape[0]].copy())

    def _gauss_newton(self, u, v, a, b, W, seg, offsets, nf):
        """``gauss_newton_steps`` steps from the centres (a, b); returns the centres, the reduced
        J^T J (Axx, Axy, Ayy) of the last pass before its update, its determinant and the mean
        unit vector (ex, ey).

        Geometric distances with R eliminated (variable projection: R(c) = mean_j |p_j - c|,
        residuals d_j = |p_j - c| - R(c), Jacobian rows -(e_j - mean e)^T with
        e_j = (p_j - c) / |p_j - c|). The J^T J kept for the covariance is that of the last pass
        (two steps are within 0.5 mm of the converged fit, 1/30 of the range noise:
        tests/lmkf/test_perception_trees.py).
        """
        steps = int(self.config.gauss_newton_steps)
        for _ in range(max(steps, 1)):
            du = u - a[seg]
            dv = v - b[seg]
            dist = np.maximum(np.hypot(du, dv), _TINY_0D)
            R = np.add.reduceat(dist, offsets) / nf
            res = dist - R[seg]
            cx = np.divide(du, dist, out=W[3])
            cy = np.divide(dv, dist, out=W[4])
            np.multiply(cx, cx, out=W[0])
            np.multiply(cx, cy, out=W[1])
            np.multiply(cy, cy, out=W[2])
            np.multiply(cx, res, out=W[5])
            np.multiply(cy, res, out=W[6])
            Sxx, Sxy, Syy, Sx, Sy, Sxr, Syr = np.add.reduceat(W, offsets, axis=1)
            ex, ey = Sx / nf, Sy / nf
            nex, ney = nf * ex, nf * ey
            Axx = Sxx - nex * ex                                  # J^T J of the reduced problem
            Axy = Sxy - nex * ey
            Ayy = Syy - ney * ey
            detA = Axx * Ayy - Axy * Axy
            if steps == 0:
                break
            a = a + (Ayy * Sxr - Axy * Syr) / detA
            b = b + (Axx * Syr - Axy * Sxr) / detA
        return a, b, Axx, Axy, Ayy, detA, ex, ey

    @staticmethod
    def _polar_cov(A, B, rc, Caa, Cab, Cbb):
        """Covariance of (range, bearing) of the centres (A, B) at range ``rc`` from that of
        (A, B), with the Jacobian of the polar conversion J = [[A/r, B/r], [-B/r^2, A/r^2]]."""
        # a few detections a scan: Python floats (the same IEEE operations in the same order as
        # numpy's elementwise ones) cost less than a dozen numpy calls
        out = []
        for a, b, r, caa, cab, cbb in zip(A.tolist(), B.tolist(), rc.tolist(), Caa.tolist(), Cab.tolist(),
                                          Cbb.tolist()):
            r2 = r * r
            j11, j12, j21, j22 = a / r, b / r, -b / r2, a / r2
            c01 = j11 * j21 * caa + (j11 * j22 + j12 * j21) * cab + j12 * j22 * cbb
            out.append(((j11 * j11 * caa + 2.0 * j11 * j12 * cab + j12 * j12 * cbb, c01),
                        (c01, j21 * j21 * caa + 2.0 * j21 * j22 * cab + j22 * j22 * cbb)))
        return np.array(out).reshape(-1, 2, 2)


def extract_trees(scan, config: TreeExtractorConfig | None = None) -> TreeDetections:
    """One-off extraction (builds a :class:`TreeExtractor`; keep one for many scans)."""
    return TreeExtractor(config)(scan)
