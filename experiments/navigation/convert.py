"""``lmkf-gym convert-policy``: rewrite a stable-baselines3 pickled policy as data only.

``SRC`` is a policy directory with ``policy.zip`` and ``vecnormalize.pkl`` (what lmkf-gym wrote
before the data-only format) or a checkpoint ``ckpt_<t>.zip`` with ``ckpt_<t>_vecnormalize.pkl``.
Opening them runs whatever code their author put into them, so the command asks for
``--trust-pickle``: convert only files whose origin you trust, once; the result
(:mod:`agents.policy_files`: ``policy.json``, ``weights.pt``, ``optimizer.pt``, ``arrays.npz``,
and ``SRC``'s JSON/CSV side files) is safe to share and to open from anyone.
"""

from __future__ import annotations

import os
import sys

from lmkf_gym.experiments.cli.args import RL_INSTALL_HINT, output_dir


def add_parser(sub) -> None:
    p = sub.add_parser("convert-policy", help="rewrite a pickled SB3 policy (policy.zip + vecnormalize.pkl) as "
                                              "data-only files (needs the rl extra)",
                       description=__doc__.splitlines()[0])
    p.add_argument("src", help="a directory with policy.zip and vecnormalize.pkl, or a checkpoint ckpt_<t>.zip")
    p.add_argument("--out", type=output_dir, required=True, help="the new policy directory (may be SRC itself)")
    p.add_argument("--trust-pickle", action="store_true",
                   help="required: loading SRC unpickles it, which runs any code its author put in it")
    p.set_defaults(func=run)


def run(args) -> int:
    try:
        # optional extra: stable_baselines3 (lmkf-gym[rl])
        import stable_baselines3  # noqa: F401
    except ImportError:
        print(f"lmkf-gym convert-policy needs the rl extra: {RL_INSTALL_HINT}", file=sys.stderr)
        return 2
    # deferred: loads gymnasium, mujoco, kept out of the command's parser
    from lmkf_gym.agents import policy_files

    if os.path.exists(args.out) and not os.path.isdir(args.out):
        raise ValueError(f"--out {args.out!r} is a file; give a directory")
    policy_files.check(args.src, trust_pickle=args.trust_pickle)
    policy_files.convert_pickled(args.src, args.out, trust_pickle=True)
    print(f"written {args.out} ({', '.join(sorted(os.listdir(args.out)))})")
    return 0
