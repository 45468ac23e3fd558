#!/usr/bin/env python3
"""False loop closures (the Vertigo protocol): flatsam's robust methods and GTSAM's
GncLMOptimizer side by side on the same corrupted graphs, in one run.

For each dataset, policy and count, false loop closures are added to the graph (seeded):

- random:          pairs of poses drawn uniformly, measurement drawn at random;
- local:           the second pose within 20 of the first;
- random-grouped:  groups of 10 consecutive pairs (i+k, j+k) sharing one measurement, so that
                   they agree with one another (a wrong place recognised over a stretch);
- local-grouped:   both.

Random measurements: translation uniform in [-10, 10] m per axis, rotation uniform in
[-pi, pi); information: the median of the graph's own loop closures' (entrywise). The corrupted
graph is written as g2o; flatsam writes its initial estimate (the file's vertices, or a tree over
the sequential edges) and both sides solve that file. Reported per case and method:

- the error (GTSAM's 0.5 sum of squared whitened residuals) of the *true* edges at the solution,
  relative to the clean optimum (plain LM on the clean graph, same start rule): "ok" within 1%;
- precision and recall of the closures rejected (flatsam: the verdicts of `solve --json`;
  GTSAM: weight < 0.5);
- iterations and solve time (flatsam: its own solve_seconds; GTSAM: optimize() only);
  the two sides alternate within each case.

Usage (from the repo root, after `bash benches/gtsam/setup.sh` and a release build):
    benches/gtsam/.venv/bin/python benches/outliers/run.py [--datasets manhattan,intel,city10000]
        [--graphs extra.g2o ...] [--counts 10,100,500,1000] [--fractions 0.1,0.5]
        [--policies random,local,random-grouped,local-grouped] [--methods gnc,switchable,dcs@1,...]
        (METHOD@W passes --robust-width W)
        [--seeds 1] [--json-out FILE] [--no-gtsam]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "gtsam"))
from compare import read_g2o, pose_key, _parse_json_stdout  # noqa: E402

import gtsam  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
DATA = REPO.parent / "shared" / "data" / "g2o"
FLATSAM_PATH = [REPO / "target" / "release" / "flatsam"]
POLICIES = ["random", "local", "random-grouped", "local-grouped"]
METHODS = ["gnc", "gnc-gm", "switchable", "max-mixture", "dcs"]
GROUP = 10
LOCAL = 20


def is_loop(e) -> bool:
    return abs(e.i - e.j) != 1


def false_closures(g, policy: str, count: int, rng: np.random.Generator):
    ids = sorted(set(g.vertices) | {e.i for e in g.edges} | {e.j for e in g.edges})
    n = len(ids)
    loops = [e.info for e in g.edges if is_loop(e)]
    info = np.median(np.stack(loops), axis=0) if loops else g.edges[0].info
    out = []
    grouped = policy.endswith("grouped")
    local = policy.startswith("local")
    while len(out) < count:
        size = min(GROUP, count - len(out)) if grouped else 1
        a = int(rng.integers(0, n - size))
        if local:
            b = a + int(rng.integers(-LOCAL, LOCAL + 1))
        else:
            b = int(rng.integers(0, n - size))
        if b < 0 or b + size > n or abs(a - b) <= 1:
            continue
        meas = (float(rng.uniform(-10, 10)), float(rng.uniform(-10, 10)),
                float(rng.uniform(-math.pi, math.pi)))
        for k in range(size):
            out.append((ids[a + k], ids[b + k], meas))
    return out, info


def write_corrupted(src: Path, dst: Path, extra, info) -> None:
    i = info
    with open(src) as fh, open(dst, "w") as out:
        text = fh.read()
        out.write(text if text.endswith("\n") else text + "\n")
        for (a, b, (x, y, t)) in extra:
            out.write(f"EDGE_SE2 {a} {b} {x:.9g} {y:.9g} {t:.9g} {i[0,0]:.9g} {i[0,1]:.9g} "
                      f"{i[0,2]:.9g} {i[1,1]:.9g} {i[1,2]:.9g} {i[2,2]:.9g}\n")


def run_flatsam(path: Path, out: Path, args: list[str]) -> dict:
    # the file's start (a chordal estimate would trust the false closures)
    cmd = [str(FLATSAM_PATH[0]), "solve", str(path), "--init", "auto", "--json", "-q", "-o", str(out)] + args
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}: {p.stderr[-400:]}")
    return _parse_json_stdout(p.stdout)


def gtsam_values(g) -> gtsam.Values:
    v = gtsam.Values()
    for i, (x, y, t) in g.vertices.items():
        v.insert(pose_key(i), gtsam.Pose2(x, y, t))
    return v


def between(e):
    return gtsam.BetweenFactorPose2(pose_key(e.i), pose_key(e.j), gtsam.Pose2(*e.meas),
                                    gtsam.noiseModel.Gaussian.Information(e.info))


def true_error(true_edges, values: gtsam.Values) -> float:
    fg = gtsam.NonlinearFactorGraph()
    for e in true_edges:
        fg.add(between(e))
    return fg.error(values)


def gtsam_gnc(init, loss: str):
    """GncLMOptimizer from init's vertices; sequential edges and the gauge prior are inliers."""
    fg = gtsam.NonlinearFactorGraph()
    first = min(init.vertices)
    fg.add(gtsam.PriorFactorPose2(pose_key(first), gtsam.Pose2(*init.vertices[first]),
                                  gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)))
    inliers = [0]
    for k, e in enumerate(init.edges):
        fg.add(between(e))
        if not is_loop(e):
            inliers.append(k + 1)
    params = gtsam.GncLMParams()
    params.setLossType(gtsam.GncLossType.TLS if loss == "tls" else gtsam.GncLossType.GM)
    params.setKnownInliers(inliers)
    opt = gtsam.GncLMOptimizer(fg, gtsam_values(init), params)
    opt.setInlierCostThresholdsAtProbability(0.99)
    t0 = time.perf_counter()
    result = opt.optimize()
    secs = time.perf_counter() - t0
    w = np.asarray(opt.getWeights())[1:]
    return result, secs, w


def judge(rejected: list[bool], is_false: list[bool]):
    tp = sum(r and f for r, f in zip(rejected, is_false))
    nrej, nfalse = sum(rejected), sum(is_false)
    precision = tp / nrej if nrej else 1.0
    recall = tp / nfalse if nfalse else 1.0
    return precision, recall, nrej


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--datasets", default="M3500,intel,city10000")
    ap.add_argument("--graphs", nargs="*", default=[], help="more g2o graphs")
    ap.add_argument("--counts", default="10,100,500,1000")
    ap.add_argument("--fractions", default="0.1,0.5", help="outliers as fractions of true closures")
    ap.add_argument("--policies", default=",".join(POLICIES))
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--json-out")
    ap.add_argument("--no-gtsam", action="store_true")
    ap.add_argument("--gtsam-loss", default="tls", choices=["tls", "gm"])
    ap.add_argument("--flatsam", default=str(FLATSAM_PATH[0]), help="the flatsam binary")
    args = ap.parse_args(argv)
    FLATSAM_PATH[0] = Path(args.flatsam)

    graphs = [DATA / f"{d}.g2o" for d in args.datasets.split(",") if d] + [Path(p) for p in args.graphs]
    methods = [m for m in args.methods.split(",") if m]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for src in graphs:
            g = read_g2o(src)
            true_loops = sum(is_loop(e) for e in g.edges)
            clean_out = tmp / "clean.g2o"
            clean_rep = run_flatsam(src, clean_out, [])
            clean = read_g2o(clean_out)
            true_edges = clean.edges
            clean_err = true_error(true_edges, gtsam_values(clean))
            # the methods on the clean graph: nothing may change
            cases = [("clean", 0, 0)]
            for pol in args.policies.split(","):
                counts = [int(c) for c in args.counts.split(",") if c]
                counts += [max(1, round(float(f) * true_loops)) for f in args.fractions.split(",") if f]
                for c in counts:
                    for seed in range(args.seeds):
                        cases.append((pol, c, seed))
            print(f"# {src.stem}: {len(g.vertices) or 'no'} vertices, {len(g.edges)} edges, "
                  f"{true_loops} true loop closures; clean optimum {clean_err:.6g} "
                  f"({clean_rep['solve_seconds']*1e3:.0f} ms)", flush=True)
            for pol, count, seed in cases:
                path = tmp / "corrupted.g2o"
                if pol == "clean":
                    extra, info = [], None
                    path.write_text(src.read_text())
                else:
                    rng = np.random.default_rng([seed, count, POLICIES.index(pol)])
                    extra, info = false_closures(g, pol, count, rng)
                    write_corrupted(src, path, extra, info)
                init_path = tmp / "init.g2o"
                run_flatsam(path, init_path, ["--max-iterations", "0"])
                init = read_g2o(init_path)
                loops = [e for e in init.edges if is_loop(e)]
                is_false = [k >= true_loops for k in range(len(loops))]
                sides = [("flatsam", m) for m in methods]
                if not args.no_gtsam:
                    sides.insert(1, ("gtsam", "gnc-" + args.gtsam_loss))
                for side, m in sides:
                    out = tmp / "out.g2o"
                    if side == "flatsam":
                        name, _, width = m.partition("@")
                        extra_args = ["--robust", name] + (["--robust-width", width] if width else [])
                        rep = run_flatsam(init_path, out, extra_args)
                        sol = read_g2o(out)
                        err = true_error(true_edges, gtsam_values(sol))
                        rejected = [v["outlier"] for v in rep["robust"]["edges"]]
                        secs = rep["solve_seconds"]
                        gnc = rep["robust"].get("gnc")
                        iters = f"{gnc['steps']}/{gnc['inner_iterations']}" if gnc else str(rep["iterations"])
                    else:
                        result, secs, w = gtsam_gnc(init, args.gtsam_loss)
                        err = true_error(true_edges, result)
                        rejected = [bool(w[k] < 0.5) for k, e in enumerate(init.edges) if is_loop(e)]
                        iters = "-"
                    prec, rec, nrej = judge(rejected, is_false)
                    rel = (err - clean_err) / clean_err
                    row = dict(dataset=src.stem, policy=pol, outliers=count, seed=seed, side=side,
                               method=m, error=err, clean=clean_err, relative=rel,
                               precision=prec, recall=rec, rejected=nrej, seconds=secs,
                               iterations=iters, ok=bool(rel <= 0.01 and (pol != "clean" or nrej == 0)))
                    rows.append(row)
                    print(f"{src.stem:10} {pol:14} {count:5} {side:7} {m:12} err {err:12.6g} "
                          f"({rel*100:+9.3f}%) prec {prec*100:6.2f}% rec {rec*100:6.2f}% "
                          f"rej {nrej:5} {secs*1e3:9.1f} ms it {iters:>8} {'ok' if row['ok'] else 'FAIL'}",
                          flush=True)
    print("\n# summary per method: cases ok, median time ratio to GTSAM GNC (same case)")
    by = {}
    for r in rows:
        by.setdefault((r["side"], r["method"]), []).append(r)
    gt = {(r["dataset"], r["policy"], r["outliers"], r["seed"]): r for r in rows if r["side"] == "gtsam"}
    for (side, m), rs in by.items():
        ok = sum(r["ok"] for r in rs)
        ratios = [r["seconds"] / gt[k]["seconds"] for r in rs
                  if (k := (r["dataset"], r["policy"], r["outliers"], r["seed"])) in gt and gt[k]["seconds"] > 0]
        minp = min(r["precision"] for r in rs)
        minr = min(r["recall"] for r in rs if r["policy"] != "clean") if any(r["policy"] != "clean" for r in rs) else 1.0
        ratio = f"{statistics.median(ratios):.3f}" if ratios else "-"
        print(f"{side:7} {m:12} ok {ok}/{len(rs)}  min precision {minp*100:.2f}%  "
              f"min recall {minr*100:.2f}%  time/GTSAM {ratio}")
    if args.json_out:
        Path(args.json_out).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
