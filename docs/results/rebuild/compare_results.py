"""Which cells of RESULTS.md's tables moved between two versions of it, and by how much.

Usage: python docs/results/rebuild/compare_results.py OLD.md NEW.md

Tables are matched by section heading and position in the section, rows by their first two cells
(and, where those repeat in a table, by their order among the rows that share them), columns by
header. Prints every cell whose text differs (old -> new, and the change of its first
number), then per section how many cells differ.
"""
import re
import sys
from collections import Counter

NUM = re.compile(r"-?\d+(?:\.\d+)?")


def tables(text):
    """{(section, i): (header cells, [row cells])} of the markdown tables of ``text``."""
    out, section, i, cur = {}, "", 0, None
    for line in text.splitlines():
        if line.startswith("#"):
            section, i, cur = line.lstrip("# ").strip(), 0, None
            continue
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if cur is None:
                cur = (cells, [])
                out[(section, i)] = cur
                i += 1
            elif not set("".join(cells)) <= set("-: "):
                cur[1].append(cells)
        else:
            cur = None
    return out


def keyed(rows):
    """{(first two cells, i): row}: i counts the earlier rows with the same first two cells."""
    seen, out = Counter(), {}
    for r in rows:
        k = tuple(r[:2])
        out[(k, seen[k])] = r
        seen[k] += 1
    return out


def main(old_path, new_path):
    old, new = tables(open(old_path).read()), tables(open(new_path).read())
    per_section = Counter()
    for key in old.keys() | new.keys():
        if key not in old or key not in new:
            print(f"[{key[0]}] table {key[1]}: only in {'new' if key in new else 'old'}")
            continue
        (ho, ro), (hn, rn) = old[key], new[key]
        rows_old, rows_new = keyed(ro), keyed(rn)
        for k in rows_new.keys() - rows_old.keys():
            print(f"[{key[0]}] row {' / '.join(k[0])} (#{k[1] + 1}): only in new")
        for k, r in rows_old.items():
            n = rows_new.get(k)
            if n is None:
                print(f"[{key[0]}] row {' / '.join(k[0])} (#{k[1] + 1}): only in old")
                continue
            for h, a in zip(ho, r):
                if h not in hn:
                    continue
                b = n[hn.index(h)]
                if a != b:
                    per_section[key[0]] += 1
                    na, nb = NUM.findall(a), NUM.findall(b)
                    d = f" ({float(nb[0]) - float(na[0]):+.4g})" if na and nb else ""
                    print(f"[{key[0]}] {' / '.join(r[:2])} | {h}: {a} -> {b}{d}")
        for h in hn:
            if h not in ho:
                print(f"[{key[0]}] table {key[1]}: new column {h!r}")
    print("\ncells that differ, per section:")
    for s, n in sorted(per_section.items()):
        print(f"  {n:5d}  {s}")


if __name__ == "__main__":
    main(*sys.argv[1:3])
