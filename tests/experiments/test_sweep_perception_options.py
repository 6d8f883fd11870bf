"""`lmkf-gym sweep --landmarks/--unknown-association/--clutter/--p-miss`: overrides of every cell.

The options reach each cell's configuration record and hash; without them every preset keeps
the hashes it had before they existed (literals recorded from main at 3a4d1d4, and the hashes of
the committed row export), so existing databases do not go stale.
"""

import csv
import functools
import gzip
import hashlib
import json
import math
import sqlite3
from pathlib import Path
from types import SimpleNamespace

import pytest

from lmkf_gym.experiments import cli
from lmkf_gym.experiments.sweeps import command, log_cache as logs_mod, perception_cells as perception, plan, tasks
from lmkf_gym.experiments.sweeps.presets import PRESETS, preset_cells, with_perception
from lmkf_gym.experiments.sweeps.store import open_store
from lmkf_gym.experiments.sweeps.tasks import config_hash, config_record, nav_task, with_perception_mode
from sweep_helpers import run_sweep

ROOT = Path(__file__).resolve().parents[2]

#: (configurations, digest of their sorted hashes) of each preset, planned on the fake logs of
#: :func:`_fake_plan` with the code of main at 3a4d1d4 (before the options existed)
PINNED = {"fig3": (2, "53f9fbcba0848fac"), "fig4": (15, "b11c2d761c289754"), "fig5": (15, "ee75f948656ac773"),
          "fig6": (30, "e63ebb300350d4fc"), "fig7": (40, "5174dc95ef4285ee"),
          "compass-bias": (12, "49c6073919c1ea52"), "nav": (9, "c24c649cefd7d721"),
          "smoother": (12, "9b5d1ed206c5ab13"), "perception": (24, "a810e8452ab7b7e1"),
          "all": (79, "6464f1cb869a7553")}


@pytest.fixture
def fake_logs(monkeypatch):
    """plan_sweep on stand-in logs: a digest per (source, scenario, speed, wheelbase), no physics,
    a fixed simulator version for the nav cells, no scan recording (the calls are listed)."""
    scans = []

    def get_log(key, log_dir, record_fn=None, pin=False):
        lg = SimpleNamespace(n_steps=int(1000 / key.speed_mps), meta={}, duration_s=100.0, landmarks=[],
                             digest=f"{key.source}-{key.scenario}-{key.speed_mps:g}-{key.wheelbase_m:g}")
        return Path(f"/nonexistent/{lg.digest}.npz"), lg, False

    monkeypatch.setattr(logs_mod, "get_log", get_log)
    monkeypatch.setattr(logs_mod, "log_digest", lambda lg: hashlib.sha256(lg.digest.encode()).hexdigest()[:16])
    monkeypatch.setattr(logs_mod, "code_version", lambda source: "sim0")
    monkeypatch.setattr(logs_mod, "load_cached", lambda p: None)
    monkeypatch.setattr(perception, "get_scans", lambda path, *a, **k: scans.append(path))
    return scans


def _fake_plan(tmp_path, preset, perception_opts=None, estimators=("lmkf",)):
    with open_store(tmp_path / f"{preset}-{len(list(tmp_path.iterdir()))}.db") as st:
        return plan.plan_sweep(preset, 1, list(estimators), store=st, log_dir=tmp_path, source="mujoco",
                                 perception=perception_opts, log=lambda *a, **k: None)


def _digest(hashes):
    return len(hashes), hashlib.sha256(",".join(sorted(hashes)).encode()).hexdigest()[:16]


@pytest.mark.parametrize("opts", [None, dict(landmarks=None, unknown_association=False, clutter_per_epoch=None,
                                             p_miss=None)])
def test_without_the_options_every_preset_keeps_its_configuration_hashes(tmp_path, fake_logs, opts):
    got = {p: _digest(_fake_plan(tmp_path, p, opts).configs) for p in PRESETS}
    assert got == PINNED


def test_the_hashes_of_the_committed_row_export_are_reproduced():
    """Every configuration of docs/results/sweep_rows.csv.gz (real databases) from its preset
    cell and log digest: the record the engine builds for an oracle, known-ids cell."""
    with gzip.open(ROOT / "docs/results/sweep_rows.csv.gz", "rt") as f:
        configs = {r["config_hash"]: r for r in csv.DictReader(f)}

    def cell_key(scenario, speed, sv, sg, st, bias, hx, hy, nav):
        return (scenario, *(round(float(x), 6) for x in (speed, sv, sg, st, bias, hx, hy)), nav)

    cells = {cell_key(c.scenario, c.speed_mps, c.noise.sigma_v_mps, math.degrees(c.noise.sigma_G_rad),
                      math.degrees(c.noise.sigma_theta_rad), math.degrees(c.noise.compass_bias_rad),
                      *c.noise.hard_iron, c.kind == "nav"): c for c in preset_cells("all")}
    assert len(configs) >= 70
    for h, r in configs.items():
        c = cells[cell_key(r["scenario"], r["speed_mps"], r["sigma_v_mps"], r["sigma_G_deg"], r["sigma_theta_deg"],
                           r["compass_bias_deg"], r["hard_iron_x"], r["hard_iron_y"], r["log_source"] == "nav")]
        rec = config_record(logs_mod.LogKey("mujoco", c.scenario, c.speed_mps), r["log_digest"], 0, c.noise)
        rec = with_perception_mode(dict(rec, log_source=r["log_source"]), c.landmarks, c.known_association)
        assert config_hash(rec) == h, r


# -- the overrides ----------------------------------------------------------------------------
def test_lidar_implies_unknown_ids_and_clutter_and_misses_replace_the_noise_fields():
    fig4 = preset_cells("fig4")
    lidar = with_perception(fig4, landmarks="lidar")
    assert len(lidar) == len(fig4) and {(c.landmarks, c.known_association) for c in lidar} == {("lidar", False)}
    assert [c.noise for c in lidar] == [c.noise for c in fig4]
    unknown = with_perception(fig4, unknown_association=True)
    assert {(c.landmarks, c.known_association) for c in unknown} == {("oracle", False)}
    noisy = with_perception(fig4, clutter_per_epoch=1.5, p_miss=0.2)
    assert {(c.noise.clutter_per_epoch, c.noise.p_miss, c.known_association) for c in noisy} == {(1.5, 0.2, True)}
    assert [c.noise.sigma_theta_rad for c in noisy] == [c.noise.sigma_theta_rad for c in fig4]
    # the perception preset's three modes collapse to one under --landmarks lidar
    assert len(with_perception(preset_cells("perception"), landmarks="lidar")) == 8
    assert with_perception(fig4) == fig4


@pytest.mark.parametrize("cells,kw,match", [
    ("fig4", dict(landmarks="lidar", clutter_per_epoch=1.0), r"--clutter 1: .*act on the oracle"),
    ("fig4", dict(landmarks="lidar", p_miss=0.1), r"--p-miss 0.1: .*with --landmarks lidar"),
    ("perception", dict(p_miss=0.1), r"--p-miss 0.1: .*the preset's lidar cells \(add --landmarks oracle\)"),
    ("fig4", dict(landmarks="camera"), r"--landmarks: invalid choice 'camera'; valid choices: oracle, lidar"),
])
def test_oracle_only_options_on_lidar_cells_are_errors_naming_the_option(cells, kw, match):
    with pytest.raises(ValueError, match=match):
        with_perception(preset_cells(cells), **kw)


def test_the_overrides_enter_each_configuration_and_lidar_cells_get_their_scans(tmp_path, fake_logs):
    base = _fake_plan(tmp_path, "fig4").configs
    plans = {name: _fake_plan(tmp_path, "fig4", opts).configs for name, opts in (
        ("lidar", dict(landmarks="lidar", unknown_association=True)), ("unknown", dict(unknown_association=True)),
        ("clutter", dict(clutter_per_epoch=2.0)), ("miss", dict(p_miss=0.3)))}
    all_hashes = [set(base)] + [set(p) for p in plans.values()]
    assert all(len(h) == 15 for h in all_hashes) and len(set().union(*all_hashes)) == 5 * 15
    lidar = list(plans["lidar"].values())
    assert {(r["log_source"], r["landmarks"], r["known_association"]) for r in lidar} == \
        {("mujoco/lidar-unknown-ids", "lidar", False)}
    # the scans of each lidar cell's log (3 speeds) are asked for at planning, beside that log
    assert {p.name for p in fake_logs} == {f"mujoco-closed_loop-{v:g}-1.npz" for v in (1, 2, 3)}
    assert {r["log_source"] for r in plans["unknown"].values()} == {"mujoco/oracle-unknown-ids"}
    assert {(r["log_source"], r["clutter_per_epoch"], r["noise"]["clutter_per_epoch"])
            for r in plans["clutter"].values()} == {("mujoco", 2.0, 2.0)}
    assert {r["p_miss"] for r in plans["miss"].values()} == {0.3}


def test_nav_cells_carry_the_mode_to_the_episode(tmp_path, fake_logs, monkeypatch):
    plan = _fake_plan(tmp_path, "nav", dict(landmarks="lidar", unknown_association=True))
    assert {r["log_source"] for r in plan.configs.values()} == {"nav/lidar-unknown-ids"}
    (task,) = plan.chunks[0][1]
    assert (task.kind, task.landmarks, task.known_association) == ("nav", "lidar", False)
    seen = {}

    def fake_episode(estimator, scenario, noise, seed, speed, **kw):
        seen.update(kw)
        raise RuntimeError("stop here")

    monkeypatch.setattr(tasks, "run_episode", fake_episode)
    with pytest.raises(RuntimeError, match="stop here"):
        nav_task(None, task)
    assert seen["sensor_kwargs"] == {"landmark_source": "lidar"}
    assert seen["estimator_config"] == {"known_association": False}


# -- the command ------------------------------------------------------------------------------
def _argv(tmp_path, *args, db="r.db", source="tiny"):
    return ["--db", str(tmp_path / db), "--log-dir", str(tmp_path / "logs"), "--out", str(tmp_path / "out"),
            "--log-source", source, "--no-progress", "--no-figures", "--workers", "1", *args]


def _configs(db):
    con = sqlite3.connect(db)
    con.row_factory = sqlite3.Row
    out = [dict(r) for r in con.execute("SELECT * FROM configs")]
    n = con.execute("SELECT config_hash, COUNT(*) FROM runs GROUP BY config_hash").fetchall()
    con.close()
    return out, dict(n)


def test_differently_overridden_sweeps_share_a_database_under_their_own_hashes_and_reruns_skip(tmp_path, capsys):
    common = ["--preset", "fig3", "--estimators", "lmkf,ekf", "--runs", "2"]
    variants = ([], ["--unknown-association"], ["--clutter", "1"], ["--p-miss", "0.2"],
                ["--unknown-association", "--clutter", "0.5", "--p-miss", "0.1"])
    for extra in variants:
        assert run_sweep(_argv(tmp_path, *common, *extra), task="synthetic") == 0
    configs, runs = _configs(tmp_path / "r.db")
    assert len(configs) == 2 * len(variants) and sorted(runs.values()) == [4] * 10   # 2 estimators x 2 seeds
    modes = {(c["scenario"], c["log_source"], c["p_miss"], c["clutter_per_epoch"],
              json.loads(c["config_json"]).get("known_association", True)) for c in configs}
    assert modes == {(s, src, pm, cl, known) for s in ("closed_loop", "open_loop") for src, pm, cl, known in (
        ("tiny", 0.0, 0.0, True), ("tiny/oracle-unknown-ids", 0.0, 0.0, False), ("tiny", 0.0, 1.0, True),
        ("tiny", 0.2, 0.0, True), ("tiny/oracle-unknown-ids", 0.1, 0.5, False))}
    capsys.readouterr()
    for extra in variants:
        assert run_sweep(_argv(tmp_path, *common, *extra), task="synthetic") == 0
        assert "8 planned, 8 already in the database, 0 ran ok" in capsys.readouterr().out


def test_a_real_oracle_sweep_with_unknown_ids_and_clutter_replays_through_the_association(tmp_path, capsys):
    argv = _argv(tmp_path, "--preset", "fig3", "--estimators", "lmkf", "--runs", "1", "--unknown-association",
                 "--clutter", "1")
    assert cli.main(["sweep", *argv]) == 0
    with open_store(tmp_path / "r.db") as st:
        rows = st.rows()
    assert len(rows) == 2 and {r["status"] for r in rows} == {"ok"}
    for r in rows:
        m = json.loads(r["metrics_json"])
        # the audited replay of the perception cells: false detections were drawn and scored
        assert m["false_detections"] > 0 and 0 <= m["misassociation_rate"] < 0.2
        assert m["rmse_position_m"] < 2.0
    with open_store(tmp_path / "r.db") as st:   # fig3's per-step error curves, as the oracle cells keep
        curves = [st.curves(c["config_hash"]) for c in st.configs()]
    assert all(len(c["lmkf"][0]) > 100 for c in curves)
    capsys.readouterr()   # a rerun skips them all (curves included)
    assert cli.main(["sweep", *argv]) == 0
    assert "2 planned, 2 already in the database, 0 ran ok" in capsys.readouterr().out


def _short_mujoco_log(key):
    from lmkf_gym.agents.waypoint_follower import WaypointFollower
    from lmkf_gym.envs import record_log
    import lmkf_gym.models as models
    from lmkf_gym.lmkf.noise import NoiseConfig
    sc = models.load_scenario(key.scenario)
    return record_log(key.scenario, WaypointFollower(sc.waypoints, key.speed_mps), speed_mps=key.speed_mps,
                      noise=NoiseConfig.noiseless(), max_steps=300)


def test_a_lidar_sweep_records_scans_beside_its_logs_and_replays_extracted_trunks(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(command, "plan_sweep", functools.partial(plan.plan_sweep, record_fn=_short_mujoco_log))
    argv = _argv(tmp_path, "--preset", "fig3", "--estimators", "lmkf", "--runs", "1", "--landmarks", "lidar",
                 source="mujoco")
    assert cli.main(["sweep", *argv]) == 0
    logs = sorted((tmp_path / "logs").glob("*.npz"))
    assert len(logs) == 2 and all(perception.scans_path(p).exists() for p in logs)
    configs, runs = _configs(tmp_path / "r.db")
    assert {(c["log_source"], json.loads(c["config_json"])["landmarks"]) for c in configs} == \
        {("mujoco/lidar-unknown-ids", "lidar")}
    with open_store(tmp_path / "r.db") as st:
        rows = st.rows()
    assert len(rows) == 2 and {r["status"] for r in rows} == {"ok"}
    for r in rows:
        m = json.loads(r["metrics_json"])
        # detections come from the extractor: fewer than the oracle reports, none of them false here
        assert 0 < m["detections"] and m["false_detections"] == 0 and m["rmse_position_m"] < 1.0


@pytest.mark.parametrize("args,match", [
    (["--landmarks", "camera"], "argument --landmarks: invalid choice: 'camera' (choose from 'oracle', 'lidar')"),
    (["--p-miss", "1.5"], "argument --p-miss: must be in [0, 1), got '1.5'"),
    (["--clutter", "-1"], "argument --clutter: must be >= 0.0, got '-1'"),
    (["--landmarks", "lidar", "--clutter", "1"], "--clutter 1: --clutter and --p-miss act on the oracle's"),
    (["--landmarks", "lidar"], "--log-source tiny: lidar cells need --log-source mujoco"),
    (["--preset", "perception", "--p-miss", "0.1"], "the preset's lidar cells (add --landmarks oracle)"),
])
def test_bad_perception_options_exit_2_naming_the_option_before_any_work(tmp_path, capsys, args, match):
    argv = _argv(tmp_path, *(["--preset", "fig3"] if "--preset" not in args else []), *args)
    with pytest.raises(SystemExit) as exc:
        cli.main(["sweep", *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert match in err and "Traceback" not in err
    assert not (tmp_path / "r.db").exists()


# -- --scenario -------------------------------------------------------------------------------
def _world(path, seed):
    """A 40 m x 30 m loop with trees 5-7 m off the route, shifted by ``seed`` (another world)."""
    import numpy as np
    from lmkf_gym.models.scenarios import Scenario
    rng = np.random.default_rng(seed)
    wp = np.array([[0, 0], [40, 0], [40, 30], [0, 30], [0, 0]], float)
    lm = np.concatenate([np.stack([np.linspace(2, 38, 6), np.full(6, y)], 1) for y in (-6.0, 6.0, 24.0, 36.0)])
    lm += rng.uniform(-1.0, 1.0, lm.shape)
    Scenario(name="w", waypoints=wp, landmarks=lm, landmark_radii=np.full(len(lm), 0.3),
             start_pose=np.zeros(3)).save(path)
    return path


def test_a_sweep_on_a_scenario_json_keys_logs_and_configurations_by_the_world(tmp_path, capsys):
    world = _world(tmp_path / "w.json", 3)
    argv = _argv(tmp_path, "--preset", "fig3", "--estimators", "lmkf", "--runs", "1", "--scenario", str(world),
                 "--landmarks", "lidar", source="mujoco")
    assert cli.main(["sweep", *argv]) == 0
    (log,) = (tmp_path / "logs").glob("*.npz")        # fig3's two paths became one
    assert log.name.startswith("mujoco-w-") and perception.scans_path(log).exists()
    configs, runs = _configs(tmp_path / "r.db")
    assert [(c["scenario"], c["log_source"]) for c in configs] == [(str(world), "mujoco/lidar-unknown-ids")]
    with open_store(tmp_path / "r.db") as st:
        (row,) = st.rows()
    m = json.loads(row["metrics_json"])
    assert row["status"] == "ok" and m["rmse_position_m"] < 1.0 and m["detections"] > 50 and m["true_seen"] >= 12
    capsys.readouterr()
    assert cli.main(["sweep", *argv]) == 0
    assert "1 planned, 1 already in the database, 0 ran ok" in capsys.readouterr().out
    # another world in the same file: another recording and configuration, the old rows kept apart
    _world(world, 4)
    assert cli.main(["sweep", *argv]) == 0
    assert len(list((tmp_path / "logs").glob("*.npz"))) == 2
    configs, runs = _configs(tmp_path / "r.db")
    assert len(configs) == 2 and sorted(runs.values()) == [1, 1]


def test_an_export_writes_a_scenario_json_relative_to_the_current_directory(tmp_path, capsys, monkeypatch):
    """The store keeps the file's absolute path (the workers load it from there); a row export
    and the markdown summary made from a directory above it write it relative to that
    directory, so an export carries no machine's paths."""
    (tmp_path / "worlds").mkdir()
    world = _world(tmp_path / "worlds" / "w.json", 3)
    argv = _argv(tmp_path, "--preset", "fig3", "--estimators", "lmkf", "--runs", "1", "--scenario", str(world),
                 source="mujoco")
    assert cli.main(["sweep", *argv]) == 0
    monkeypatch.chdir(tmp_path)
    capsys.readouterr()
    assert cli.main(["results", "export", "--db", str(tmp_path / "r.db")]) == 0
    header, row = capsys.readouterr().out.strip().splitlines()[:2]
    assert header.startswith("scenario,") and row.startswith("worlds/w.json,")
    assert cli.main(["results", "export", "--db", str(tmp_path / "r.db"), "--format", "markdown"]) == 0
    out = capsys.readouterr().out
    assert "| worlds/w.json |" in out and str(tmp_path) not in out
    (tmp_path / "other").mkdir()   # a directory not above the file: its absolute path
    monkeypatch.chdir(tmp_path / "other")
    assert cli.main(["results", "export", "--db", str(tmp_path / "r.db")]) == 0
    assert capsys.readouterr().out.splitlines()[1].startswith(f"{world},")


def test_a_scenario_json_is_keyed_by_its_name_and_contents_not_by_where_it_lies(tmp_path, capsys):
    """The same world file in another directory (another checkout) is the same configuration,
    replay and nav cells alike: a rerun resumes; the file changed is another configuration."""
    import shutil

    for d in ("a", "b"):
        (tmp_path / d).mkdir()
    here, there = _world(tmp_path / "a" / "w.json", 3), tmp_path / "b" / "w.json"
    shutil.copy(here, there)
    for preset, extra, n_cells in (("fig3", [], 1), ("nav", ["--nav-route-m", "10"], 9)):
        db = f"{preset}.db"
        argv = lambda world: ["sweep", *_argv(tmp_path, "--preset", preset, "--estimators", "lmkf", "--runs", "1",
                                              "--scenario", str(world), *extra, db=db, source="mujoco")]
        assert cli.main(argv(here)) == 0
        capsys.readouterr()
        assert cli.main(argv(there)) == 0
        assert f"{n_cells} planned, {n_cells} already in the database, 0 ran ok" in capsys.readouterr().out
        _world(there, 4)                                  # another world under the same name
        assert cli.main(argv(there)) == 0
        assert f"{n_cells} planned, 0 already in the database, {n_cells} ran ok" in capsys.readouterr().out
        configs, runs = _configs(tmp_path / db)
        assert len(configs) == 2 * n_cells and sorted(runs.values()) == [1] * (2 * n_cells)
        shutil.copy(here, there)                          # back to the first world


@pytest.mark.parametrize("args,match", [
    (["--scenario", "nowhere.json"], "argument --scenario: nowhere.json: scenario file nowhere.json does not exist"),
    (["--scenario", "forest"], "argument --scenario: unknown scenario 'forest'; valid: closed_loop, open_loop"),
])
def test_a_bad_scenario_is_an_argparse_error(tmp_path, capsys, args, match):
    with pytest.raises(SystemExit) as exc:
        cli.main(["sweep", *_argv(tmp_path, "--preset", "fig3", *args)])
    assert exc.value.code == 2 and match in capsys.readouterr().err


def test_a_scenario_json_with_the_tiny_log_source_is_an_error(tmp_path, capsys):
    world = _world(tmp_path / "w.json", 3)
    with pytest.raises(SystemExit) as exc:
        cli.main(["sweep", *_argv(tmp_path, "--preset", "fig3", "--scenario", str(world))])
    assert exc.value.code == 2 and "--scenario: --log-source tiny drives its own" in capsys.readouterr().err
