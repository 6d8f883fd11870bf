"""The grids of the sweeps: the paper's simulation study (Section 3.1, figs. 3-7) and beyond.

Each preset is a tuple of :class:`Cell` s: a path (scenario), a speed and a
:class:`~lmkf.noise.NoiseConfig`; every estimator runs on every cell with the seeds
``0 .. runs-1`` (the same seed gives every estimator the same noise sequence: paired runs).
Unless a preset says otherwise the noise is the paper's Table 1 (sigma_r 0.1 m,
sigma_phi 1 deg, 25 m range, 2 s observation period, 10 Hz control), and sigma_G and
sigma_theta are varied together, as on the paper's x axes.

=============  =============================================================================
preset         grid
=============  =============================================================================
fig3           v = 2 m/s, sigma_v 0.2 m/s, sigma_G = sigma_theta = 2 deg, closed and open loop;
               stores the per-step position error (RMSE over time)
fig4           closed loop, v in {1, 2, 3} m/s, sigma_G = sigma_theta in {1..5} deg, sigma_v 0.1
fig5           the same on the open loop
fig6           the cells of fig4 and fig5 (the figure is the spread of the RMSE over the runs)
fig7           v = 2 m/s, sigma_v in {0.1, 0.2, 0.3, 0.4} m/s, sigma_G = sigma_theta in {1..5}
               deg, both paths
compass-bias   beyond the paper: v = 2 m/s, Table 1 noise, plus a constant compass bias in
               {0, 1, 2, 5} deg or a hard-iron offset of 0.05 or 0.1 of the earth field, both
               paths; the filters assume white compass noise (they do not know the bias)
nav            beyond the paper: closed-loop navigation on the estimate (the waypoint follower
               acts on each estimator's pose, ``LMKF/CarSlamNav-v0``) on the first 200 m of the
               closed loop, v in {1, 2, 3} m/s, sigma_G = sigma_theta in {1, 3, 5} deg
smoother       the smoothing reference: fig4 and fig5 cells at v in {1, 3} m/s and
               sigma_G = sigma_theta in {1, 3, 5} deg, to run with the opt-in ``isam2`` beside the
               filters (``--estimators isam2,lmkf,...``; docs/evaluation.md)
perception     beyond the paper: every estimator under (oracle, known ids), (oracle, unknown
               ids) and (lidar, unknown ids: trunks extracted from the noisy scan), v in {1, 3}
               m/s, sigma_G = sigma_theta in {1, 5} deg, both paths
               (:mod:`experiments.sweeps.perception_cells`); not part of ``all``; it may share a
               database with the paper's sweeps: the paper's report and figures use the
               rows of the oracle with ids only (``experiments.analysis.dataset.perception_mode``)
all            every cell above but perception (each configuration once)
=============  =============================================================================

``lmkf-gym sweep --landmarks/--unknown-association/--clutter/--p-miss`` apply to every cell of
the chosen preset (:func:`with_perception`), and ``--scenario`` puts every cell on one path
(:func:`with_scenario`); without them the cells are exactly the preset's.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from lmkf_gym.experiments.cli.args import LANDMARK_SOURCES, check_oracle_only
from lmkf_gym.lmkf.noise import NoiseConfig

SCENARIOS = ("closed_loop", "open_loop")
SPEEDS_MPS = (1.0, 2.0, 3.0)
SIGMAS_DEG = (1.0, 2.0, 3.0, 4.0, 5.0)
SIGMA_V_MPS = (0.1, 0.2, 0.3, 0.4)
COMPASS_BIAS_DEG = (0.0, 1.0, 2.0, 5.0)
HARD_IRON = ((0.05, 0.0), (0.1, 0.0))
NAV_SPEEDS_MPS = (1.0, 2.0, 3.0)
NAV_SIGMAS_DEG = (1.0, 3.0, 5.0)
NAV_ROUTE_M = 200.0  # the first 200 m of the closed-loop route


@dataclass(frozen=True)
class Cell:
    """One configuration of a sweep: path, speed, noise; ``kind`` 'replay' or 'nav'.

    ``curve`` asks the task to store the per-step position error (fig3); ``nees_curve`` the per-step NEES (figs. 4, 5:
    the step-by-step consistency test of the report). ``landmarks``
    ("oracle" or "lidar") and ``known_association`` select the perception of the run
    (:mod:`experiments.sweeps.perception_cells`; the defaults are the oracle with true ids).
    """

    scenario: str
    speed_mps: float
    noise: NoiseConfig
    kind: str = "replay"
    curve: bool = False
    landmarks: str = "oracle"
    known_association: bool = True
    nees_curve: bool = False

    @property
    def sigma_deg(self) -> float:
        """sigma_theta in degrees (= sigma_G on the paper's grids)."""
        return math.degrees(self.noise.sigma_theta_rad)


def paper_noise(sigma_deg: float, sigma_v_mps: float = 0.1, **others) -> NoiseConfig:
    """Table 1 noise with sigma_G = sigma_theta = ``sigma_deg`` and the given sigma_v."""
    return NoiseConfig.from_degrees(sigma_G_deg=sigma_deg, sigma_theta_deg=sigma_deg,
                                    sigma_v_mps=sigma_v_mps, **others)


def _fig3():
    return tuple(Cell(s, 2.0, paper_noise(2.0, 0.2), curve=True) for s in SCENARIOS)


def _speed_grid(scenario):
    return tuple(Cell(scenario, v, paper_noise(sig), nees_curve=True) for v in SPEEDS_MPS for sig in SIGMAS_DEG)


def _fig7():
    return tuple(Cell(s, 2.0, paper_noise(sig, sv)) for s in SCENARIOS for sv in SIGMA_V_MPS
                 for sig in SIGMAS_DEG)


def _compass_bias():
    cells = [Cell(s, 2.0, paper_noise(1.0, compass_bias_deg=b)) for s in SCENARIOS for b in COMPASS_BIAS_DEG]
    cells += [Cell(s, 2.0, paper_noise(1.0, hard_iron=h)) for s in SCENARIOS for h in HARD_IRON]
    return tuple(cells)


def _nav():
    return tuple(Cell("closed_loop", v, paper_noise(sig), kind="nav") for v in NAV_SPEEDS_MPS
                 for sig in NAV_SIGMAS_DEG)


SMOOTHER_SPEEDS_MPS = (1.0, 3.0)
SMOOTHER_SIGMAS_DEG = (1.0, 3.0, 5.0)


def _smoother():
    return tuple(Cell(s, v, paper_noise(sig)) for s in SCENARIOS for v in SMOOTHER_SPEEDS_MPS
                 for sig in SMOOTHER_SIGMAS_DEG)


PERCEPTION_SPEEDS_MPS = (1.0, 3.0)
PERCEPTION_SIGMAS_DEG = (1.0, 5.0)
#: (landmark source, known ids) of the perception preset
PERCEPTION_MODES = (("oracle", True), ("oracle", False), ("lidar", False))


def _perception():
    return tuple(Cell(s, v, paper_noise(sig), landmarks=src, known_association=known)
                 for s in SCENARIOS for v in PERCEPTION_SPEEDS_MPS for sig in PERCEPTION_SIGMAS_DEG
                 for src, known in PERCEPTION_MODES)


def _dedupe(cells):
    seen, out = set(), []
    for c in cells:
        if c not in seen:
            seen.add(c)
            out.append(c)
    return tuple(out)


def preset_cells(name: str) -> tuple[Cell, ...]:
    """The cells of preset ``name``; unknown name -> ValueError listing the presets."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; valid choices: {', '.join(PRESETS)}")
    if name == "all":
        return _dedupe(c for p in PRESETS if p not in ("all", "perception") for c in preset_cells(p))
    return PRESETS[name]()


def with_perception(cells, *, landmarks=None, unknown_association=False, clutter_per_epoch=None,
                    p_miss=None) -> tuple[Cell, ...]:
    """The cells with the perception options of ``lmkf-gym sweep`` applied to each.

    ``landmarks`` ("oracle" or "lidar", None: each cell's own) sets :attr:`Cell.landmarks`;
    lidar detections carry no ids, so a lidar cell has ``known_association=False`` (as in the
    SLAM wrapper), and ``unknown_association`` sets it False on every cell. ``clutter_per_epoch``
    and ``p_miss`` (None: each cell's own) replace those fields of the cell's noise; they act
    on the oracle's detections, so a nonzero value on a lidar cell is a ValueError naming the
    option. Cells that become equal are kept once. With no option given the cells are returned
    unchanged (the same configurations and hashes as the preset's).
    """
    if landmarks is not None and landmarks not in LANDMARK_SOURCES:
        raise ValueError(f"--landmarks: invalid choice {landmarks!r}; valid choices: {', '.join(LANDMARK_SOURCES)}")
    out = []
    for c in cells:
        src = c.landmarks if landmarks is None else landmarks
        where = "--landmarks lidar" if landmarks else "the preset's lidar cells (add --landmarks oracle)"
        check_oracle_only(src, clutter_per_epoch, p_miss, where=where)
        noise = c.noise
        changes = {k: float(v) for k, v in (("clutter_per_epoch", clutter_per_epoch), ("p_miss", p_miss))
                   if v is not None}
        if changes:
            noise = dataclasses.replace(noise, **changes)
        known = c.known_association and not unknown_association and src != "lidar"
        out.append(dataclasses.replace(c, noise=noise, landmarks=src, known_association=known))
    return _dedupe(out)


def with_scenario(cells, scenario: str) -> tuple[Cell, ...]:
    """The cells on ``scenario`` (a stored name or a scenario .json path) instead of their own
    path; cells that become equal (fig6's closed- and open-loop twins) are kept once."""
    return _dedupe(dataclasses.replace(c, scenario=scenario) for c in cells)


PRESETS = {
    "fig3": _fig3,
    "fig4": lambda: _speed_grid("closed_loop"),
    "fig5": lambda: _speed_grid("open_loop"),
    "fig6": lambda: _speed_grid("closed_loop") + _speed_grid("open_loop"),
    "fig7": _fig7,
    "compass-bias": _compass_bias,
    "nav": _nav,
    "smoother": _smoother,
    "perception": _perception,
    "all": None,
}
