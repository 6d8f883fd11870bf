"""The shared number types of experiments/cli/args.py: bad values exit 2 naming the option."""

import argparse

import pytest

from lmkf_gym.experiments.cli import args


@pytest.mark.parametrize("kind, bad, message", [
    (args.positive_float, "0", "must be > 0.0, got '0'"),
    (args.positive_float, "inf", "expected a finite number, got 'inf'"),
    (args.nonnegative_float, "-0.5", "must be >= 0.0, got '-0.5'"),
    (args.positive_int, "0", "must be >= 1, got '0'"),
    (args.positive_int, "1.5", "expected an integer, got '1.5'"),
    (args.nonnegative_int, "-1", "must be >= 0, got '-1'"),
])
def test_bad_value_exits_2_naming_the_option(kind, bad, message, capsys):
    p = argparse.ArgumentParser()
    p.add_argument("--value", type=kind)
    with pytest.raises(SystemExit) as exc:
        p.parse_args(["--value", bad])
    assert exc.value.code == 2
    assert f"argument --value: {message}" in capsys.readouterr().err


def test_good_values_parse_to_their_kind():
    assert args.positive_float("2.5") == 2.5
    assert args.nonnegative_float("0") == 0.0
    assert args.positive_int("3") == 3 and isinstance(args.positive_int("3"), int)
    assert args.nonnegative_int("0") == 0


def test_jsonable_gives_strict_json_for_nan_inf_and_numpy_scalars():
    import json
    import math

    import numpy as np

    from lmkf_gym.experiments.cli.jsonable import jsonable

    x = {"a": math.nan, "b": [1.0, math.inf, (np.float64(-np.inf), np.int64(3))], "c": {"d": np.float32(0.5)},
         "e": "nan", "f": None, "g": True}
    out = json.loads(json.dumps(jsonable(x), allow_nan=False))
    assert out == {"a": None, "b": [1.0, None, [None, 3]], "c": {"d": 0.5}, "e": "nan", "f": None, "g": True}
    assert type(jsonable(np.int64(3))) is int
