#!/usr/bin/env python3
"""Two rotorwatch builds side by side on `bench ceemdan`, for a noisy shared host.

Runs pairs of `BIN bench ceemdan --rules RULE --threads 1 --windows 2` back to back, swapping
the order each pair, and prints each build's median and minimum per-window time and the median
(and quartiles) of the pairs' ratios new / old: adjacent runs see the same spell, so the ratio
is steadier than either time. Also checks that both builds ran the same number of sifts.

    python3 docs/tools/ab_ceemdan.py OLD_BIN NEW_BIN PAIRS RULE [extra bench args]
"""
import statistics
import subprocess
import sys


def run(exe, rule, extra):
    out = subprocess.run([exe, "bench", "ceemdan", "--rules", rule, "--threads", "1", "--windows", "2", *extra],
                         capture_output=True, text=True, check=True).stdout
    row = next(l for l in out.splitlines() if l.startswith(rule.split(":")[0])).split()
    # rule threads plan_s median_s rt envelopes sifts ns/smp/sift ...
    return float(row[3]), int(row[6]), float(row[7])


def main():
    old, new, pairs, rule, extra = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4], sys.argv[5:]
    a, b = [], []
    for p in range(pairs):
        if p % 2:
            a.append(run(old, rule, extra))
            b.append(run(new, rule, extra))
        else:
            b.append(run(new, rule, extra))
            a.append(run(old, rule, extra))
    ratios = sorted(y[0] / x[0] for x, y in zip(a, b))
    med = statistics.median
    print(f"{rule}: old median {med(x[0] for x in a):.3f} s (min {min(x[0] for x in a):.3f}), "
          f"new median {med(y[0] for y in b):.3f} s (min {min(y[0] for y in b):.3f}); "
          f"new/old per pair median {med(ratios):.3f} (quartiles {ratios[len(ratios) // 4]:.3f}-{ratios[3 * len(ratios) // 4]:.3f}); "
          f"sifts {a[0][1]} / {b[0][1]}; ns/smp/sift old {med(x[2] for x in a):.2f} new {med(y[2] for y in b):.2f}")
    if {x[1] for x in a} != {y[1] for y in b}:
        sys.exit("the builds ran different numbers of sifts: not the same schedule")


if __name__ == "__main__":
    main()
