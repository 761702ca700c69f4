"""Procedural circuits: a thousand seeds of ``random_track`` through the checks of
:mod:`validation.procedural_tracks` (docs/tracks.md, "Procedural circuits").

    python benchmarks/procedural_tracks.py               # seeds 0-999 (a few minutes)
    python benchmarks/procedural_tracks.py --seeds 5000  # seeds 0-4999

Prints how many circuits fail a check (and which), how many have a hairpin under 30 m, a
straight over 700 m and a left and a right within 60 m, and the spread of their lengths.
``tests/test_procedural_tracks.py`` checks seeds 0-119 the same way.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from validation.procedural_tracks import survey


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=1000, help="seeds 0 .. N-1 (default 1000)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    r = survey(range(args.seeds))
    n = r["circuits"]
    print(f"random_track, seeds 0-{n - 1}: {n - len(r['invalid'])} of {n} pass every check")
    for seed, why in r["invalid"].items():
        print(f"  seed {seed}: {why}")
    for name, label in (
        ("hairpin", "a hairpin under 30 m"),
        ("long_straight", "a straight over 700 m"),
        ("chicane", "a left and a right within 60 m"),
    ):
        print(f"  {label:32s} {r[name]:5d} ({100 * r[name] / n:.1f} %)")
    print(
        f"  length: {r['length_min_m'] / 1e3:.2f} to {r['length_max_m'] / 1e3:.2f} km, "
        f"median {r['length_median_m'] / 1e3:.2f} km ({time.perf_counter() - t0:.0f} s)"
    )
    return r


if __name__ == "__main__":
    main()
