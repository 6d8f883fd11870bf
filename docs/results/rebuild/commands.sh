#!/usr/bin/env bash
# Rebuild the study database of RESULTS.md from the repository (docs/report.md, "Rebuilding the
# database"): import the committed rows on the committed physics logs, replay the per-step curves
# the export does not hold (fig. 3's error over time, the per-step NEES of the fig. 4 / fig. 5
# cells; the rows themselves are kept), then write the report. Resumable: rerunning a stage skips
# what the database already holds. Usage: bash docs/results/rebuild/commands.sh [DB] [stage...]
#   stages: import fig3 fig5 fig4 ekf_compass report perception (default: all, in this order)
# The perception stage works on a database of its own, $P_DB (default out/perception.db).
set -euo pipefail
DB=${1:-out/sweeps.db}; shift || true
STAGES=${*:-import fig3 fig5 fig4 ekf_compass report perception}
P_DB=${P_DB:-out/perception.db}
P_LOGS=out/perception-logs    # a copy of docs/results/logs: the lidar stage records its scans beside the logs
LOGS=docs/results/study_logs
CLI=(nice -n 10 lmkf-gym)
COMMON=(--runs 50 --workers 2 --db "$DB" --log-dir "$LOGS" --pin-logs --out out/sweeps --no-figures --no-progress)
CURVES=lmkf,lmkf_corr,lmkf_nosteer,ekf,unfs,ckf,ickf      # ekf_compass: its own stage below
for stage in $STAGES; do
  echo "== $stage $(date -u +%H:%M:%S)"
  case $stage in
    import) "${CLI[@]}" results import --csv docs/results/sweep_rows.csv.gz --db "$DB" --log-dir "$LOGS" ;;
    fig3|fig4|fig5) "${CLI[@]}" sweep --preset "$stage" --estimators "$CURVES" "${COMMON[@]}" ;;
    # ekf_compass records each step's estimate after that step's compass (issue 23 sec. 5): its
    # replay rows are rerun with the current code (row and curves replaced together; fig6's cells
    # are fig4's and fig5's). The nav rows stay as imported: an episode of today's env draws other
    # noise (new seed streams, CHANGELOG 2026-12-25), so a nav rerun is a new recording of all
    # 3,600 episodes, for a database of its own.
    ekf_compass) for p in fig3 fig4 fig5 fig7 compass-bias; do
                   "${CLI[@]}" sweep --preset "$p" --estimators ekf_compass --rerun-stale "${COMMON[@]}"
                 done ;;
    report) "${CLI[@]}" results report --db "$DB" ;;
    # the perception study's ekf_compass rows were wrapped in the association audit, which hid the
    # compass capability from the feeder (fixed in 189d38a): rerun them (1,200 replays, 6.5 CPU-min
    # by the export's task times), then rewrite the summary and the export
    perception) mkdir -p "$P_LOGS" && cp -n docs/results/logs/*.npz "$P_LOGS"/
                "${CLI[@]}" results import --csv docs/results/perception_rows.csv.gz --db "$P_DB" --log-dir "$P_LOGS" --preset perception
                "${CLI[@]}" sweep --preset perception --runs 50 --estimators ekf_compass --rerun-stale --workers 2 \
                  --db "$P_DB" --log-dir "$P_LOGS" --pin-logs --out out/sweeps --no-figures --no-progress
                python docs/results/rebuild/perception_ekf_compass.py "$P_DB" --write
                "${CLI[@]}" results export --db "$P_DB" --out out/perception_rows.csv
                gzip -9n < out/perception_rows.csv > docs/results/perception_rows.csv.gz ;;
    *) echo "unknown stage $stage (valid: import fig3 fig5 fig4 ekf_compass report perception)" >&2; exit 2 ;;
  esac
done
echo "== done $(date -u +%H:%M:%S)"
