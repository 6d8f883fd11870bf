"""One closed-loop navigation episode on a SLAM estimate, and its metrics.

:func:`run_episode` drives ``LMKF/CarSlamNav-v0`` with Bailey's waypoint follower
(:class:`agents.EstimateFollower`) acting on the estimate; :func:`episode_metrics` reduces its
per-step arrays to the numbers every command reports (``compare``'s table, the ``nav`` sweep
rows). Not a command: the sweep tasks and ``compare`` both import it.
"""

from __future__ import annotations

import numpy as np

from lmkf_gym.lmkf import metrics as M


def run_episode(estimator: str, scenario, noise, seed: int, speed_mps: float, *,
                route_length_m=None, max_time_s=None, estimator_config=None,
                at_waypoint_m: float = 1.0, at_goal_m: float | None = None,
                sensor_kwargs: dict | None = None) -> dict:
    """Drive one episode of CarSlamNav with the waypoint follower on ``estimator``'s estimate.

    Returns per-step arrays (``t``, ``true_xy``, ``est_xy``, ``true_pose``, ``est_pose``,
    ``pos_cov``, ``error``, ``nees``, ``cross_track``, ``estimator_ms``; for a smoother also
    ``smoothed_pose``, its batch optimum after the last step) and the outcome (``success``, ``time_to_goal_s``,
    ``collision``, ``estimator_failed``, ``failure``, ``stopped_short``), the final map
    (``map_ids``, ``map_means``, ``map_covs``) and ``landmark_rmse_m``.
    """
    # deferred: loads gymnasium, mujoco, kept out of the command's parser
    from lmkf_gym.agents.estimate_follower import EstimateFollower
    # deferred: compare's parser module imports this one (lmkf-gym --help imports no MuJoCo)
    from lmkf_gym.envs.car_nav import CarSlamNavEnv, shortened_scenario
    from lmkf_gym.envs.task import CLOSED_LOOP_MARGIN_S, route_time_limit_s

    scenario = shortened_scenario(scenario, route_length_m)
    length = scenario.path_length
    time_limit_s = (float(max_time_s) if max_time_s else
                    route_time_limit_s(length, speed_mps, margin_s=CLOSED_LOOP_MARGIN_S))
    env = CarSlamNavEnv(estimator, scenario, noise, estimator_config=estimator_config,
                        at_waypoint_m=at_waypoint_m, at_goal_m=at_goal_m, time_limit_s=time_limit_s,
                        timing_info=True, **(sensor_kwargs or {}))  # e.g. landmark_source="lidar"
    try:
        vmax = float(env.action_space.high[0])
        if speed_mps > vmax + 1e-12:
            raise ValueError(f"--speed {speed_mps} exceeds the car's speed limit {vmax} m/s")
        follower = EstimateFollower(speed_mps)
        obs, info = env.reset(seed=int(seed))
        rows = []
        ms = [info["estimator_ms"]]
        rows.append((0.0, *info["true_pose"][:2], *obs["pose"][:2], *obs["position_cov"].ravel(),
                     info["position_error_m"], info["nees"], info["cross_track_m"],
                     info["true_pose"][2], obs["pose"][2]))
        terminated = truncated = False
        stopped_short = False
        while not (terminated or truncated):
            action = follower.act(obs, env.dt)
            if follower.done:  # the estimate says "arrived" but the episode goes on: it missed
                stopped_short = True
                break
            obs, _, terminated, truncated, info = env.step(action)
            ms.append(info["estimator_ms"])
            if info["estimator_failed"]:
                break
            rows.append((info["time_s"], *info["true_pose"][:2], *obs["pose"][:2],
                         *obs["position_cov"].ravel(), info["position_error_m"], info["nees"],
                         info["cross_track_m"], info["true_pose"][2], obs["pose"][2]))
        a = np.asarray(rows, dtype=float)
        est = env.estimator
        success = bool(info.get("goal_reached", False))
        out = dict(
            estimator=estimator, seed=int(seed), t=a[:, 0], true_xy=a[:, 1:3], est_xy=a[:, 3:5],
            true_pose=a[:, [1, 2, 12]], est_pose=a[:, [3, 4, 13]],
            pos_cov=a[:, 5:9].reshape(-1, 2, 2), error=a[:, 9], nees=a[:, 10], cross_track=a[:, 11],
            estimator_ms=np.asarray(ms), success=success,
            time_to_goal_s=float(info["time_s"]) if success else float("nan"),
            collision=bool(info.get("collision", False)), estimator_failed=bool(info["estimator_failed"]),
            failure=info["estimator_failure"], stopped_short=stopped_short,
            landmark_rmse_m=float(info.get("landmark_rmse_m", float("nan"))),
            map_ids=est.landmark_ids, map_means=est.landmark_means, map_covs=est.landmark_covs,
            route=env.route.waypoints.copy(), landmarks=np.asarray(env.scenario.landmarks).copy(),
            route_length_m=length)
        if out["estimator_failed"]:
            out["landmark_rmse_m"] = float("nan")
        elif est.is_smoother:   # (isam2): its batch optimum
            smoothed = est.batch_solve()[0]
            if smoothed.shape[0] >= a.shape[0]:
                out["smoothed_pose"] = smoothed[:a.shape[0]]
        return out
    finally:
        env.close()


def episode_metrics(ep: dict) -> dict:
    """Scalar metrics of one episode of :func:`run_episode`.

    ``rmse_position_m`` = sqrt(mean_k |p_hat_k - p_k|^2); ``max_position_error_m`` is the
    maximum |p_hat_k - p_k| over the steps; cross-track errors are of the true reference point;
    the mean NEES skips step 0 (the initial covariance) and non-finite steps; the trajectory
    errors of :func:`lmkf.metrics.trajectory_metrics` (ATE without and with SE(2) alignment,
    RPE over 10 m and per frame). All from :mod:`lmkf.metrics`.
    """
    err = np.asarray(ep["error"], dtype=float)
    ct = np.abs(np.asarray(ep["cross_track"], dtype=float))
    nees = np.asarray(ep["nees"], dtype=float)[1:]
    nees = nees[np.isfinite(nees)]
    return dict(
        success=float(ep["success"]), collision=float(ep["collision"]),
        estimator_failed=float(ep["estimator_failed"]), stopped_short=float(ep["stopped_short"]),
        time_to_goal_s=ep["time_to_goal_s"], cross_track_m=float(ct.mean()) if ct.size else float("nan"),
        max_cross_track_m=float(ct.max()) if ct.size else float("nan"),
        rmse_position_m=M.rmse(err), max_position_error_m=M.max_abs_error(err),
        rmse_landmarks_m=ep["landmark_rmse_m"], nees_mean=float(nees.mean()) if nees.size else float("nan"),
        ms_per_step=float(np.mean(ep["estimator_ms"])), n_steps=float(err.size),
        route_length_m=float(ep["route_length_m"]),
        **(M.trajectory_metrics(ep["est_pose"], ep["true_pose"]) if "est_pose" in ep else {}),
        **({"batch_rmse_position_m": M.rmse(M.position_errors(ep["smoothed_pose"], ep["true_pose"]))}
           if "smoothed_pose" in ep else {}))
