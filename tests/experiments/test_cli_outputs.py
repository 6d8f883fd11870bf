"""The CLI's promise for outputs and extreme arguments (issue 22 sec. 6): a path that is a file, a
directory, or a place where nothing can be written, a seed beyond the store's integers, a JSON
argument nested 50,000 deep, a full disk: one error line naming the option, exit status 2, and
(where it can be checked) before any work starts."""

import os

import pytest

from lmkf_gym.experiments.cli import main

#: a place where nothing can be created, even by root (sysfs)
READ_ONLY = "/sys/lmkf-gym-out"


def _fails(capsys, argv) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2, err
    first, *rest = err.strip().splitlines()
    assert "Traceback" not in err and (not rest or (len(rest) == 1 and rest[0].startswith("(see 'lmkf-gym "))), err
    return first


#: commands whose --out is a directory, with arguments that would otherwise start real work
DIR_COMMANDS = {
    "compare": ["compare", "--runs", "1", "--estimators", "lmkf"],
    "demo": ["demo"],
    "sweep": ["sweep", "--preset", "fig4", "--runs", "1", "--log-source", "tiny"],
    "victoria-park": ["victoria-park", "--max-scans", "10"],
    "imitate": ["imitate", "--episodes", "1"],
    "train": ["train", "--timesteps", "64"],
}


@pytest.mark.parametrize("command", sorted(DIR_COMMANDS))
@pytest.mark.parametrize("case", ["existing file", "inside a file", "read-only place"])
def test_an_output_directory_that_cannot_be_one_is_refused_before_any_work(tmp_path, capsys, command, case):
    f = tmp_path / "taken.png"
    f.write_text("mine")
    out = {"existing file": str(f), "inside a file": str(f / "sub"), "read-only place": READ_ONLY}[case]
    argv = DIR_COMMANDS[command] + ["--out", out]
    if command == "sweep":
        argv += ["--db", str(tmp_path / "s.db")]
    first = _fails(capsys, argv)
    assert first.startswith(f"lmkf-gym {command}: error: argument --out: ")
    assert ("not writable" in first) if case == "read-only place" else ("is a file, not a directory" in first)
    assert f.read_text() == "mine" and not (tmp_path / "s.db").exists() and not os.path.exists(READ_ONLY)


@pytest.mark.parametrize("argv", [
    ["evaluate", "--policy", "follower", "--episodes", "1", "--episodes-csv", "{dir}"],
    ["results", "export", "--db", "{dir}/none.db", "--out", "{dir}"],
    ["results", "report", "--db", "{dir}/none.db", "--out", "{dir}"],
])
def test_an_output_file_that_is_a_directory_or_unwritable_is_refused(tmp_path, capsys, argv):
    for target, expected in ((str(tmp_path), "is a directory"), (READ_ONLY + "/x.csv", "not writable")):
        args = [a.replace("{dir}", str(tmp_path)) for a in argv]
        args[-1] = target
        first = _fails(capsys, args)
        assert expected in first and ": error: argument --" in first


def test_a_full_disk_is_one_line_naming_the_file(capsys):
    """/dev/full: every write fails with ENOSPC (was: a raw OSError traceback, exit 1)."""
    first = _fails(capsys, ["evaluate", "--policy", "follower", "--episodes", "1", "--world-kwargs",
                            '{"route_length_m": 80}', "--episodes-csv", "/dev/full"])
    assert first == "lmkf-gym evaluate: error: /dev/full: No space left on device"


def test_a_first_seed_beyond_the_stores_integers_is_refused_before_the_database_opens(tmp_path, capsys):
    db = tmp_path / "s.db"
    first = _fails(capsys, ["sweep", "--preset", "fig4", "--runs", "50", "--first-seed", str(2 ** 63 - 1),
                            "--log-source", "tiny", "--db", str(db), "--out", str(tmp_path / "o")])
    assert "--first-seed 9223372036854775807 with --runs 50" in first and f"0 .. {2 ** 63 - 50}" in first
    assert not db.exists()


@pytest.mark.parametrize("command", ["evaluate", "train", "imitate"])
def test_world_kwargs_nested_50000_deep_is_one_line(tmp_path, capsys, command):
    argv = {"evaluate": ["evaluate", "--policy", "follower", "--episodes", "1"],
            "train": ["train", "--timesteps", "64", "--out", str(tmp_path / "r")],
            "imitate": ["imitate", "--episodes", "1", "--out", str(tmp_path / "r")]}[command]
    first = _fails(capsys, argv + ["--world-kwargs", "[" * 50_000 + "]" * 50_000])
    assert first.startswith(f"lmkf-gym {command}: error: --world-kwargs is nested too deeply")
    assert not (tmp_path / "r").exists()


DEEP = "[" * 50_000 + "]" * 50_000


def test_files_nested_50000_deep_are_format_errors_not_recursion_errors(tmp_path, capsys):
    """A scenario file, a sensor log's meta and a policy.json nested 50,000 deep (was: a raw
    RecursionError from json's decoder)."""
    import pathlib
    import shutil

    import numpy as np

    from lmkf_gym.agents import policy_files
    from lmkf_gym.lmkf.log import LogFormatError, SensorLog

    scenario = tmp_path / "deep.json"
    scenario.write_text(DEEP)
    first = _fails(capsys, ["compare", "--scenario", str(scenario), "--runs", "1"])
    assert "nested too deeply to be a scenario" in first

    repo = pathlib.Path(__file__).resolve().parents[2]
    log = next((repo / "docs" / "results" / "logs").glob("*.npz"))
    with np.load(log, allow_pickle=False) as z:
        fields = {k: z[k] for k in z.files}
    fields["meta"] = np.array(DEEP)
    np.savez(tmp_path / "deep_log.npz", **fields)
    with pytest.raises(LogFormatError, match="meta is nested too deeply"):
        SensorLog.load(tmp_path / "deep_log.npz")

    policy = tmp_path / "policy"
    shutil.copytree(repo / "agents" / "policies" / "lmkf_d1_seed0", policy)
    (policy / "policy.json").write_text(DEEP)
    with pytest.raises(policy_files.PolicyFormatError, match="nested too deeply"):
        policy_files.check(str(policy))


def test_world_kwargs_whose_route_cannot_be_built_are_one_line(capsys):
    """`--world-kwargs '{"route_length_m": 40}'` passes the range check (40-3000 m) but level 0's
    4 corners with their 10 m arcs do not fit in 40 m: no route in 88 of 100 seeds, which was a raw
    RuntimeError traceback in the middle of the run."""
    first = _fails(capsys, ["evaluate", "--policy", "follower", "--episodes", "1", "--seed0", "2147483648",
                            "--world-kwargs", '{"route_length_m": 40}'])
    assert first.startswith("lmkf-gym evaluate: error: random_world(seed=2147483648, difficulty=0): no open route")
    assert "route_length_m (40.0, 40.0) with n_corners 4" in first
