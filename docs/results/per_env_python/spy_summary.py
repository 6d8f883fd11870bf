"""Summarise a py-spy ``--format raw`` profile of profile_loop.py: the share of each function
(inclusive) and of each source line (self) in the per-env Python of a step (samples inside
step_begin / step_end, not in step_physics and not in a reset outside a step).

    python spy_summary.py PROFILE.txt [N_LINES]
"""

import collections
import sys


def main(path, n_lines=40):
    incl, self_line = collections.Counter(), collections.Counter()
    python = physics = 0
    for line in open(path):
        stack, count = line.rstrip().rsplit(" ", 1)
        count = int(count)
        frames = stack.split(";")
        names = [f.split(" (")[0].split(".")[-1] for f in frames]
        if "step_physics" in names:
            physics += count
            continue
        if not any(n in ("step_begin", "step_end") for n in names):
            continue
        python += count
        self_line[frames[-1]] += count
        seen = set()
        for f in frames:
            name = f.split(" (")[0] + " (" + f.split("(")[-1].split(":")[0] + ")"
            if name not in seen:
                seen.add(name)
                incl[name] += count
    print(f"samples: per-env Python {python}, physics {physics} (ratio {python / physics:.2f})")
    print("-- inclusive share of the per-env Python, by function")
    for name, v in incl.most_common(n_lines):
        print(f"{100 * v / python:6.1f} %  {name}")
    print("-- self share, by source line")
    for name, v in self_line.most_common(n_lines):
        print(f"{100 * v / python:6.1f} %  {name}")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 40)
