#!/usr/bin/env python3
"""Replay a reloc-pdr factor log through GTSAM's ISAM2, one update per `update` row.

The factor log (docs/FORMATS.md, "Observations and factor log") has the header
`kind,i,j,z0,z1,s0,s1,robust,c` and rows `prior2` (PriorFactorPoint2), `between2`
(BetweenFactorPoint2), `update`, and the rows that only reloc-pdr's own solver reads or that
have no ISAM2 equivalent: `solver` (reloc-pdr's solver settings; ISAM2 takes the options below
instead), `init2` (the initial value of the node the next `between2` introduces, used here too)
and `converge` (the final convergence pass: the `--final-updates` empty updates run there, or at
the end of a log without it). Noise models are `noiseModel.Diagonal.Sigmas([s0, s1])`,
wrapped in `noiseModel.Robust.Create(mEstimator.<Kernel>.Create(c), ...)` unless `robust` is
`none`. A new node is initialised as `reloc-pdr fuse` does: at the prior's value when a prior
introduces it, else at the current estimate of the previous node plus the between increment.

Writes `i,x,y` for every variable after the last update and prints JSON timing statistics
(`n_vars`, `n_factors`, `n_updates`, `total_update_seconds`, and the per-update `median`, `p90`,
`p99`, `max` in microseconds), the same keys as `reloc-pdr fuse`. Only `isam.update(...)` is
timed.

Usage: gtsam_replay.py --factor-log LOG.csv --out EST.csv [--relinearize-threshold T]
       [--relinearize-skip N] [--final-updates N]

Defaults (relinearizeThreshold 1e-4, relinearizeSkip 1, 3 empty updates at the end) make
ISAM2 converge to the batch optimum within a millimetre on robust logs; GTSAM's own default
threshold (0.1) leaves Tukey weights stale by more than that.
"""

import argparse
import csv
import json
import math
import sys
import time

import gtsam
import numpy as np


def kernel(name, c):
    m = gtsam.noiseModel.mEstimator
    return {"tukey": m.Tukey, "huber": m.Huber, "cauchy": m.Cauchy}[name].Create(c)


def noise(s0, s1, robust, c):
    base = gtsam.noiseModel.Diagonal.Sigmas(np.array([s0, s1]))
    if robust == "none":
        return base
    return gtsam.noiseModel.Robust.Create(kernel(robust, c), base)


def percentile(sorted_values, p):
    """Nearest-rank percentile (as reloc-pdr fuse)."""
    if not sorted_values:
        return 0.0
    rank = min(max(int(math.ceil(p * len(sorted_values))), 1), len(sorted_values))
    return sorted_values[rank - 1]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--factor-log", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--relinearize-threshold", type=float, default=1e-4,
                    help="ISAM2 relinearizeThreshold; GTSAM refreshes Tukey weights only when a "
                         "variable moves more than this (default 1e-4 m for 1 mm parity)")
    ap.add_argument("--relinearize-skip", type=int, default=1)
    ap.add_argument("--final-updates", type=int, default=3,
                    help="extra empty updates after the last row (more relinearisation)")
    args = ap.parse_args()

    params = gtsam.ISAM2Params()
    params.setRelinearizeThreshold(args.relinearize_threshold)
    params.relinearizeSkip = args.relinearize_skip
    isam = gtsam.ISAM2(params)

    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    pending = {}  # initial values not yet handed to ISAM2
    n_vars = 0
    n_factors = 0
    micros = []
    converged = False

    def current(i):
        if i in pending:
            return pending[i]
        return isam.calculateEstimatePoint2(i)

    def introduce(i, p):
        nonlocal n_vars
        values.insert(i, p)
        pending[i] = p
        n_vars += 1

    with open(args.factor_log, newline="") as f:
        rows = csv.reader(f)
        header = next(rows)
        if [h.strip() for h in header] != ["kind", "i", "j", "z0", "z1", "s0", "s1", "robust", "c"]:
            sys.exit(f"{args.factor_log}:1: bad header")
        for line, row in enumerate(rows, start=2):
            kind = row[0]
            if kind == "prior2":
                i = int(row[1])
                z = np.array([float(row[3]), float(row[4])])
                if i == n_vars:
                    introduce(i, z)
                c = float(row[8]) if row[7] != "none" else 0.0
                graph.add(gtsam.PriorFactorPoint2(
                    i, z, noise(float(row[5]), float(row[6]), row[7], c)))
                n_factors += 1
            elif kind == "between2":
                i, j = int(row[1]), int(row[2])
                d = np.array([float(row[3]), float(row[4])])
                if n_vars == 0 and i == 0:
                    introduce(0, np.zeros(2))
                if j == n_vars:
                    introduce(j, np.asarray(current(i)) + d)
                graph.add(gtsam.BetweenFactorPoint2(
                    i, j, d, noise(float(row[5]), float(row[6]), "none", 0.0)))
                n_factors += 1
            elif kind == "init2":
                introduce(int(row[1]), np.array([float(row[3]), float(row[4])]))
            elif kind == "solver":
                pass
            elif kind == "converge":
                for _ in range(args.final_updates):
                    isam.update()
                converged = True
            elif kind == "update":
                start = time.perf_counter()
                isam.update(graph, values)
                micros.append((time.perf_counter() - start) * 1e6)
                graph = gtsam.NonlinearFactorGraph()
                values = gtsam.Values()
                pending.clear()
            else:
                sys.exit(f"{args.factor_log}:{line}: unknown kind {kind!r}")
    if not converged:
        for _ in range(args.final_updates):
            isam.update()

    est = isam.calculateEstimate()
    with open(args.out, "w") as f:
        f.write("i,x,y\n")
        for i in range(n_vars):
            p = est.atPoint2(i)
            f.write(f"{i},{float(p[0])!r},{float(p[1])!r}\n")
    s = sorted(micros)
    print(json.dumps({
        "n_vars": n_vars,
        "n_factors": n_factors,
        "n_updates": len(s),
        "total_update_seconds": sum(s) * 1e-6,
        "median": percentile(s, 0.5),
        "p90": percentile(s, 0.9),
        "p99": percentile(s, 0.99),
        "max": s[-1] if s else 0.0,
    }, indent=2))


if __name__ == "__main__":
    main()
