"""Checks a trainer run on two data bundles against the runs on each: its pair counts are the
sums of theirs, and its validation at the start is their pair-weighted mean.

usage: check_bundles_together.py FIRST.log SECOND.log BOTH.log
"""
import re
import sys

COUNTS = re.compile(r"train: (\d+) homography and (\d+) real training pairs; "
                    r"(\d+) homography validation pairs, (\d+) real")
START = re.compile(r"validation MMA@3 at the start ([0-9.e-]+)(?:; real pairs MMA@3 ([0-9.e-]+), "
                   r"correct ([0-9.e-]+) of)?")


def read(path):
    text = open(path, encoding="utf-8").read()
    counts, start = COUNTS.search(text), START.search(text)
    if not counts or not start:
        sys.exit(f"{path}: no pair counts or start validation")
    values = [float(v) if v is not None else None for v in start.groups()]
    return [int(n) for n in counts.groups()], values


def weighted(a, na, b, nb):
    return (a * na + b * nb) / (na + nb)


def main():
    (first, first_val), (second, second_val), (both, both_val) = map(read, sys.argv[1:4])
    sums = [a + b for a, b in zip(first, second)]
    if both != sums:
        sys.exit(f"pair counts {both}, expected the sums {sums}")
    if min(first[0], second[0], first[1]) == 0:
        sys.exit(f"the bundles should hold homography and real pairs: {first} {second}")
    expected = weighted(first_val[0], first[2], second_val[0], second[2])
    if abs(both_val[0] - expected) > 2e-6:
        sys.exit(f"homography validation {both_val[0]}, expected {expected}")
    # Only the first bundle has real validation pairs: the run on both sees just those.
    if second[3] != 0 or both_val[1:] != first_val[1:]:
        sys.exit(f"real validation {both_val[1:]}, expected {first_val[1:]}")
    print("two bundles together: counts", both, "validation", both_val)


if __name__ == "__main__":
    main()
