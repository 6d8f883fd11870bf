"""Write the stored scenarios ``models/scenarios/{closed_loop,open_loop}.json``.

Run ``python -m models.make_scenarios`` (add ``--check`` to only compare with the stored files).
The construction is :func:`models.scenario_construction.paper_scenario` with the seeds below, so the files
are reproducible. Prints each route's length, landmark count, the fraction of the route with at
least two landmarks within 25 m in the forward 180 deg, and the smallest landmark clearance.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from lmkf_gym.models.routes import densify, distance_to_polyline
from lmkf_gym.models.scenario_construction import paper_scenario, visibility_fraction
from lmkf_gym.models.scenarios import SCENARIO_NAMES, load_scenario_file, scenario_path

SEEDS = {"closed_loop": 139, "open_loop": 63}


def describe(sc) -> str:
    clearance = distance_to_polyline(sc.landmarks, densify(sc.waypoints, 0.5)) - sc.landmark_radii
    frac = visibility_fraction(sc.waypoints, sc.landmarks)
    lo = sc.waypoints.min(axis=0).round(1).tolist()
    hi = sc.waypoints.max(axis=0).round(1).tolist()
    return (f"{sc.name}: {sc.path_length:.1f} m, {sc.n_landmarks} landmarks, "
            f">=2 visible on {100 * frac:.1f} % of the route, min clearance {clearance.min():.2f} m, "
            f"route bounds {lo}..{hi}, {len(sc.waypoints)} waypoints")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare with the stored files only")
    args = parser.parse_args(argv)
    status = 0
    for name in SCENARIO_NAMES:
        sc = paper_scenario(name, SEEDS[name])
        print(describe(sc))
        if args.check:
            stored = load_scenario_file(scenario_path(name))
            same = (np.allclose(stored.waypoints, sc.waypoints, atol=1e-5)
                    and np.allclose(stored.landmarks, sc.landmarks, atol=1e-5))
            print(f"  stored file {'matches' if same else 'DIFFERS'}")
            status |= not same
        else:
            sc.save(scenario_path(name))
            print(f"  wrote {scenario_path(name)}")
    return status


if __name__ == "__main__":
    sys.exit(main())
