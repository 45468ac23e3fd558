#!/usr/bin/env python3
"""Certification measurements on every 2D pose graph (issue: global optimum and its certificate).

For each dataset in DATA (default ../shared/data/g2o relative to the repo root):
  - LM from the default initialisation (file vertices, or spanning tree): final error, time;
  - `flatsam solve --global` (staircase + certificate, then LM refinement): rank reached, relaxed
    cost, certified or not, relative duality gap, global-solve time, verification time alone;
  - `flatsam certify` of the LM solution: certified or not, its gap, time;
  - initialisations tree / chordal / lago: error after initialisation and after LM.
Prints markdown tables. Times are medians of --repeats runs (single process each).
Usage: python3 benches/certify/run.py [--data DIR] [--datasets a,b] [--repeats N] [--flatsam PATH]
"""
import argparse, json, os, statistics, subprocess, sys, tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def run(exe, args):
    o = subprocess.run([exe] + args, capture_output=True, text=True)
    if o.returncode != 0:
        raise RuntimeError(f"{' '.join(args)}: {o.stderr.strip()}")
    return json.loads(o.stdout)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=os.path.join(ROOT, "..", "shared", "data", "g2o"))
    ap.add_argument("--datasets", default="")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--flatsam", default=os.path.join(ROOT, "target", "release", "flatsam"))
    a = ap.parse_args()
    names = [d for d in a.datasets.split(",") if d] or sorted(
        f[:-4] for f in os.listdir(a.data) if f.endswith(".g2o"))
    rows, inits = [], []
    tmp = tempfile.mkdtemp()
    for name in names:
        path = os.path.join(a.data, name + ".g2o")
        try:
            lm = [run(a.flatsam, ["solve", path, "--json", "-q"]) for _ in range(a.repeats)]
            gl = [run(a.flatsam, ["solve", path, "--global", "--json", "-q"]) for _ in range(a.repeats)]
            sol = os.path.join(tmp, name + "-lm.g2o")
            run(a.flatsam, ["solve", path, "--json", "-q", "-o", sol])
            ce = [run(a.flatsam, ["certify", path, sol, "--json"]) for _ in range(a.repeats)]
        except RuntimeError as e:
            print(f"[{name}] skipped: {e}", file=sys.stderr)
            continue
        med = lambda xs: statistics.median(xs) * 1e3
        g = gl[0]["global"]
        c = g["certificate"]
        rows.append((name, lm[0]["poses"], lm[0]["edges"], lm[0]["final_error"], med([r["solve_seconds"] for r in lm]),
                     gl[0]["final_error"], g["rank"], c["relaxed_cost"], c["certified"], c["relative_gap"],
                     med([r["global"]["seconds"] for r in gl]), med([r["global"]["verify_seconds"] for r in gl]),
                     ce[0]["certified"], ce[0]["relative_gap"], med([r["total_seconds"] for r in ce])))
        for init in ["tree", "chordal", "lago"]:
            try:
                r0 = run(a.flatsam, ["solve", path, "--init", init, "--max-iterations", "0", "--json", "-q"])
                r1 = run(a.flatsam, ["solve", path, "--init", init, "--json", "-q"])
                inits.append((name, init, r0["initial_error"], r1["final_error"], r1["iterations"]))
            except RuntimeError as e:
                inits.append((name, init, float("nan"), float("nan"), 0))
        print(f"[{name}] done", file=sys.stderr)
    print("| dataset | poses | edges | LM error | LM ms | global+LM error | rank | relaxed cost | certified | rel. gap | global ms | verify ms | LM solution certified | its gap | certify ms |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|---|---:|---:|")
    for r in rows:
        print("| %s | %d | %d | %.6f | %.1f | %.6f | %d | %.6f | %s | %.1e | %.1f | %.1f | %s | %.1e | %.1f |" % (
            r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], "yes" if r[8] else "no", r[9], r[10], r[11],
            "yes" if r[12] else "no", r[13], r[14]))
    print()
    print("| dataset | init | error after init | error after LM | LM iterations |")
    print("|---|---|---:|---:|---:|")
    for r in inits:
        print("| %s | %s | %.6g | %.6f | %d |" % r)


if __name__ == "__main__":
    main()
