"""``lmkf-gym results model-error``: how far the MuJoCo car departs from eq. (1), and whether
telling the filters about it makes them consistent.

    lmkf-gym results model-error [--log-dir out/study-logs] [--runs 20] [--sigmas 1,3]
                                 [--estimators lmkf,lmkf_corr,ekf_compass,ekf] [--out FILE]

1. On each noise-free study log (closed and open loop, 1-3 m/s) the residual of eq. (1) per
   step (:func:`lmkf.model_error.measure_model_error`): along and across the direction of
   motion and in heading, and the process noise equivalent to it. The across-track part is
   compared with the discretisation of eq. (1): the car moves continuously, along the chord
   of its arc, i.e. along theta_k + G_k + dtheta_k / 2 rather than theta_k + G_k, which puts
   v dt dtheta / 2 across the track each step (``discretisation share``: the fraction of the
   across-track mean square that this term explains).
2. At 3 m/s, the step-by-step NEES test (:func:`experiments.analysis.dataset.stepwise_nees`)
   of each estimator over N seeds with the model-error switch off and on
   (``FilterConfig.matching(model_error=...)``), and on the kinematic log of the same path
   (Bailey's simulator: the truth follows eq. (1) exactly) as the control.

Seeds 0..N-1 give the same noise as the sweep's runs of the same cell.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from lmkf_gym.experiments.cli.args import output_file
from lmkf_gym.experiments.sweeps.log_cache import LogKey, get_log
from lmkf_gym.experiments.sweeps.presets import paper_noise
from lmkf_gym.lmkf.angles import wrap_angle
from lmkf_gym.lmkf.model_error import measure_model_error, motion_residuals
from lmkf_gym.lmkf.registry import check_names
from lmkf_gym.lmkf.replay import replay

PATHS = ("closed_loop", "open_loop")
SPEEDS = (1.0, 2.0, 3.0)


def residual_rows(log_dir) -> list[dict]:
    """One dict per MuJoCo study log: residual statistics and the discretisation share."""
    out = []
    for scenario in PATHS:
        for v in SPEEDS:
            _, log, _ = get_log(LogKey("mujoco", scenario, v, 1.0), log_dir, pin=True)
            m = measure_model_error(log)
            res = motion_residuals(log)
            P = log.true_pose
            chord = 0.5 * log.speed[:-1] * log.dt[:-1] * wrap_angle(np.diff(P[:, 2]))
            keep = np.isfinite(P[1:]).all(axis=1) & np.isfinite(P[:-1]).all(axis=1) & (log.speed[:-1] >= 0.05)
            chord = chord[keep]
            share = 1.0 - float(np.mean((res[:, 1] - chord) ** 2) / np.mean(res[:, 1] ** 2))
            out.append(dict(scenario=scenario, speed_mps=v, m=m, discretisation_share=share))
    return out


def consistency_rows(log_dir, estimators, sigmas, runs, speed=3.0) -> list[dict]:
    """The step-by-step NEES test at ``speed`` with the switch off / on, and on the kinematic log."""
    # deferred: loads scipy, kept out of the command's parser
    from lmkf_gym.experiments.analysis.dataset import stepwise_nees
    # deferred: the envs package loads gymnasium and mujoco, kept out of the command's parser
    from lmkf_gym.envs.sensor_noise import with_noise
    out = []
    for scenario in PATHS:
        _, mj, _ = get_log(LogKey("mujoco", scenario, speed, 1.0), log_dir, pin=True)
        _, kin, _ = get_log(LogKey("kinematic", scenario, speed, 1.0), log_dir, pin=True)
        me = measure_model_error(mj).model_error
        for sig in sigmas:
            noise = paper_noise(sig)
            for est in estimators:
                row = dict(scenario=scenario, sigma_deg=sig, estimator=est)
                for label, log, switch in (("off", mj, None), ("on", mj, me), ("kinematic", kin, None)):
                    curves = {s: replay(with_noise(log, noise, s), est, seed=s, model_error=switch).nees for s in range(runs)}
                    row[label] = stepwise_nees(curves)
                out.append(row)
    return out


def markdown(res_rows, cons_rows, runs, argv) -> str:
    L = ["# The MuJoCo car against eq. (1), and the model-error switch\n",
         f"Written by `lmkf-gym {argv}` (`experiments/analysis/model_error_study.py`).\n",
         "## Residual of eq. (1) per step on the noise-free study logs\n",
         "Per control step (0.1 s): mean and rms of the residual along and across the direction of motion "
         "(mm), rms of the heading residual (deg); the equivalent process noise added by the switch "
         "(sigma_v in m/s, sigma_G in deg); the share of the across-track mean square explained by the "
         "discretisation of eq. (1) (motion along the chord, v dt dtheta / 2 across the track).\n",
         "| path | v (m/s) | steps | along mean / rms (mm) | across mean / rms (mm) | heading rms (deg) | "
         "sigma_v,model (m/s) | sigma_G,model (deg) | discretisation share |", "|---|---|---|---|---|---|---|---|---|"]
    for r in res_rows:
        m = r["m"]
        L.append(f"| {r['scenario']} | {r['speed_mps']:g} | {m.n_steps} | {1e3 * m.along_mean_m:.2f} / "
                 f"{1e3 * m.along_rms_m:.2f} | {1e3 * m.cross_mean_m:.2f} / {1e3 * m.cross_rms_m:.2f} | "
                 f"{math.degrees(m.heading_rms_rad):.4f} | {m.model_error.sigma_v_mps:.4f} | "
                 f"{math.degrees(m.model_error.sigma_G_rad):.3f} | {100 * r['discretisation_share']:.0f} % |")
    L += ["", f"## Consistency at 3 m/s with the switch off and on ({runs} runs a cell)\n",
          "Percentage of the steps whose N-run average NEES of the (x, y) estimate lies inside the two-sided 95 % "
          "band chi2(2N)/N (about 95 % for a consistent filter), time-averaged NEES in brackets (reading only). "
          "`off`: the sweep's setting; `on`: `FilterConfig.matching(model_error=measure_model_error(log)"
          ".model_error)`; `kinematic`: the same path driven by Bailey's simulator, whose truth follows eq. (1) "
          "exactly (the control: no model gap).\n",
          "| path | sigma (deg) | estimator | off | on | kinematic |", "|---|---|---|---|---|---|"]
    fmt = lambda t: "-" if t is None else f"{100 * t.fraction_inside:.0f} % ({t.time_average:.2f})"  # noqa: E731
    for r in cons_rows:
        L.append(f"| {r['scenario']} | {r['sigma_deg']:g} | {r['estimator']} | {fmt(r['off'])} | {fmt(r['on'])} | "
                 f"{fmt(r['kinematic'])} |")
    return "\n".join(L) + "\n"


def add_parser(rs) -> None:
    """Register ``model-error`` under ``lmkf-gym results``."""
    p = rs.add_parser("model-error", help="the car's departure from eq. (1) and the model-error switch",
                      description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--log-dir", default="out/study-logs")
    p.add_argument("--runs", type=int, default=20, help="seeds per cell (default 20)")
    p.add_argument("--sigmas", default="1,3", help="sigma_G = sigma_theta values in deg (default 1,3)")
    p.add_argument("--estimators", default="lmkf,lmkf_corr,ekf_compass,ekf")
    p.add_argument("--out", type=output_file, default=None, help="also write the markdown to this file")
    p.set_defaults(func=main)


def main(args) -> int:
    if args.runs < 2:
        raise ValueError(f"--runs must be >= 2, got {args.runs}")
    try:
        sigmas = [float(s) for s in args.sigmas.split(",")]
    except ValueError:
        raise ValueError(f"--sigmas must be comma-separated numbers in deg, got {args.sigmas!r}") from None
    if not all(math.isfinite(s) and s > 0 for s in sigmas):
        raise ValueError(f"--sigmas must be > 0, got {args.sigmas!r}")
    estimators = check_names(args.estimators, field="--estimators")
    argv = (f"results model-error --log-dir {args.log_dir} --runs {args.runs} --sigmas {args.sigmas} "
            f"--estimators {','.join(estimators)}")
    text = markdown(residual_rows(args.log_dir), consistency_rows(args.log_dir, estimators, sigmas, args.runs),
                    args.runs, argv)
    print(text)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text)
    return 0
