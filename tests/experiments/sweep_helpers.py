"""Run the sweep command with the synthetic stand-in task, which the CLI does not offer.

``run_sweep(argv, task=...)`` parses ``lmkf-gym sweep`` arguments and calls the engine with a
task kind; run as a script (``python sweep_helpers.py [--task SPEC] ARGS...``) it does the
same in a process of its own, for the SIGKILL and concurrency tests. A synthetic sweep writes
only into a database of its own (the store refuses a database of real rows).
"""

from __future__ import annotations

import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
HELPER = os.path.abspath(__file__)


def run_sweep(argv, task: str = "replay", **kwargs) -> int:
    from lmkf_gym.experiments import cli
    from lmkf_gym.experiments.sweeps import command
    parser = cli.build_parser()
    args = parser.parse_args(["sweep", *argv])
    try:
        return command.main(args, task=task, **kwargs)
    except ValueError as exc:
        print(f"lmkf-gym sweep: error: {exc}", file=sys.stderr)
        return 2


def split_task(argv):
    """(argv without ``--task SPEC``, SPEC or 'replay')."""
    argv = list(argv)
    if "--task" in argv:
        i = argv.index("--task")
        spec = argv[i + 1]
        del argv[i:i + 2]
        return argv, spec
    return argv, "replay"


def helper_cmd(*argv):
    """Command line of a sweep in its own process (``--task`` understood)."""
    return [sys.executable, HELPER, *argv]


if __name__ == "__main__":
    sys.path.insert(0, ROOT)
    rest, spec = split_task(sys.argv[1:])
    ttl = os.environ.get("LMKF_TEST_CLAIM_TTL_S")
    sys.exit(run_sweep(rest, task=spec, **({"claim_ttl_s": float(ttl)} if ttl else {})))
