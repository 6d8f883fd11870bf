"""RESULTS.md rebuilt from the repository: the committed row export on the committed physics
logs gives the report's tables again, and the hand-written summary quotes only numbers of the
data it cites (experiments.analysis.notes_check)."""

import pathlib
import re

from lmkf_gym.experiments import cli
from lmkf_gym.experiments.analysis import notes_check, report
from lmkf_gym.experiments.analysis.dataset import load

ROOT = pathlib.Path(__file__).resolve().parents[2]


def _results():
    text = (ROOT / "RESULTS.md").read_text()
    notes = (ROOT / "docs/results/notes.md").read_text().strip()
    assert text.count(notes) == 1, "RESULTS.md's summary is not docs/results/notes.md as it stands"
    return text, notes, text.replace(notes, "")


def _section(text, title):
    i = text.index(title)
    j = text.find("\n## ", i + 1)
    return re.sub(r"!\[[^\]]*\]\([^)]*\)\n\n", "", text[i:j if j > 0 else None]).strip()


def test_the_committed_summary_quotes_only_numbers_of_the_data_it_cites(monkeypatch):
    monkeypatch.chdir(ROOT)
    _, notes, generated = _results()
    assert len(notes_check.prose_numbers(notes)) > 150
    assert notes_check.unsupported(notes, generated) == []


def test_a_number_the_cited_data_does_not_hold_is_caught(monkeypatch):
    monkeypatch.chdir(ROOT)
    _, notes, generated = _results()
    assert "7.04x less RMSE than EKF" in notes
    wrong = notes.replace("7.04x less RMSE than EKF", "7.14x less RMSE than EKF")
    assert [n for n, _ in notes_check.unsupported(wrong, generated)] == ["7.14"]
    # the claims' numbers are in the claims section only: without it (a rebuild of 0 replays) they fail
    no_claims = generated.replace(_section(generated, "## The paper's claims"), "")
    missing = [n for n, _ in notes_check.unsupported(notes, no_claims)]
    assert "7.04" in missing and "7.26" in missing and "8.84" in missing
    # a page cited by a link supports its paragraph's numbers (docs/results/model_error.md: 1.46 mm)
    assert "1.46 mm" in notes
    assert "1.46" in [n for n, _ in notes_check.unsupported(notes.replace("docs/results/model_error.md", "x.md"),
                                                            generated)]


def test_the_report_of_a_database_without_the_data_flags_the_summary(tmp_path, monkeypatch):
    """A report of 0 replays keeps the summary but says under it which numbers no data backs."""
    monkeypatch.chdir(ROOT)
    empty = tmp_path / "empty.db"
    from lmkf_gym.experiments.sweeps.store import open_store
    with open_store(empty) as st:
        st.require_content("real")
    out = tmp_path / "RESULTS.md"
    report.write_report(load(empty), db=str(empty), out=str(out), figures_dir=str(tmp_path / "f"),
                        csv_path=str(tmp_path / "rows.csv"), notes="docs/results/notes.md")
    text = out.read_text()
    assert "from 0 finished replays" in text and "7.04x" in text
    flag = next(line for line in text.splitlines() if line.startswith("**Check of the summary:"))
    assert "7.04" in flag


def test_the_committed_export_rebuilds_the_compass_bias_section_of_results_md(tmp_path, monkeypatch):
    """`results import` of the committed export (its compass-bias rows, on the committed logs)
    and the report's code give RESULTS.md's compass-bias section again, character for character.
    (Every section was compared so on the whole export on 2026-12-25: docs/report.md.)"""
    monkeypatch.chdir(ROOT)
    db = str(tmp_path / "cb.db")
    assert cli.main(["results", "import", "--csv", "docs/results/sweep_rows.csv.gz", "--db", db,
                     "--log-dir", "docs/results/study_logs", "--preset", "compass-bias"]) == 0
    paper = load(db).in_mode("oracle")
    got = "\n".join(report.figure_sections(paper, paper.estimators(), {}))
    title = "## Beyond the paper: compass bias"
    assert _section(got, title) == _section((ROOT / "RESULTS.md").read_text(), title)
