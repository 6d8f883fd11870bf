"""Mutations that tests/experiments/test_results_rebuild.py must catch (a test that cannot fail is not done).

A pytest plugin: with ``MUT`` set, the compass-bias rebuild test runs on a broken import or report.
From the checkout's root:

    for m in none drop perturb empty report_drop; do
      MUT=$m PYTHONPATH=docs/results/rebuild python -m pytest -q -p mutations \\
        tests/experiments/test_results_rebuild.py -k compass_bias
    done

* ``drop``: one compass-bias row of the export is left out of the import;
* ``perturb``: one compass-bias run's position RMSE times ``F`` (default 1.05);
* ``empty``: the import imports no row;
* ``report_drop``: the report leaves out the EKF+compass column.

Measured 2026-12-25: ``none`` passes; ``drop``, ``perturb`` (F = 1.05 and 1.1), ``empty`` and
``report_drop`` fail; F = 1.005 and 1.02 pass (one run of 50 changed by 2 % moves the cell's mean
by 0.04 %, below the 3 printed decimals).
"""
import csv
import gzip
import os

import pytest

MUT = os.environ.get("MUT", "")


@pytest.fixture(autouse=True)
def _mutate(monkeypatch, tmp_path):
    from lmkf_gym.experiments.analysis import dataset, report
    import_rows = dataset.import_rows

    def mutated_import(csv_path, db, *args, **kwargs):
        with gzip.open(csv_path, "rt", newline="") as f:
            rows = list(csv.DictReader(f))
        fields = list(rows[0])
        biased = [i for i, r in enumerate(rows) if r.get("compass_bias_deg") not in ("", "0", "0.0")]
        if MUT == "drop":
            del rows[biased[0]]
        elif MUT == "perturb":
            r = rows[biased[0]]
            r["rmse_position_m"] = repr(float(r["rmse_position_m"]) * float(os.environ.get("F", "1.05")))
        elif MUT == "empty":
            rows = []
        path = tmp_path / "mutated.csv"
        with open(path, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=fields)
            w.writeheader()
            w.writerows(rows)
        return import_rows(str(path), db, *args, **kwargs)

    if MUT in ("drop", "perturb", "empty"):
        monkeypatch.setattr(dataset, "import_rows", mutated_import)
    elif MUT == "report_drop":
        sections = report.figure_sections
        monkeypatch.setattr(report, "figure_sections",
                            lambda paper, ests, *a, **k: sections(paper, [e for e in ests if e != "ekf_compass"], *a, **k))
    elif MUT not in ("", "none"):
        raise ValueError(f"MUT={MUT!r}; valid choices: none, drop, perturb, empty, report_drop")
    yield
