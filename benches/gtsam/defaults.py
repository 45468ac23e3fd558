#!/usr/bin/env python3
"""What a user sees first: `flatsam solve FILE` with its defaults against GTSAM's
LevenbergMarquardtOptimizer from the file's own vertices, side by side in one run.

Unlike compare.py, the two sides do not start from the same values: flatsam runs
as a user runs it (its default start, `--init best`, may be the chordal
estimate; its default ordering), and GTSAM starts from the file's vertices (or
the chained odometry edges for files without vertices), as its users start it.
The question is the issue's: does the default solve reach the best-known error,
and in what fraction of GTSAM's time?

- flatsam's time is its whole solve: the problem's construction with the start
  (`load_seconds`, which includes parsing the file) plus `solve_seconds`.
- GTSAM's time is optimizer.optimize() alone (the graph is built beforehand).
- g2o's Gauss-Newton (when g2opy is installed, see g2o_peer.py) starts where GTSAM
  does; its time is optimize(k) alone for the iterations k it needs to converge, its
  error is GTSAM's measure of its solution.
- The best-known error is the lower of both finals and of the certified global
  optimum when `--global` finds it (`flatsam solve --global`, run once).
- Repeats alternate the two sides; times are medians.

Run with the venv that benches/gtsam/setup.sh makes:
    benches/gtsam/.venv/bin/python benches/gtsam/defaults.py [--datasets a,b] [--data DIR]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import compare as c  # noqa: E402  (the same readers, problem builder and GTSAM runner)
import g2o_peer  # noqa: E402  (g2o's Gauss-Newton, when the g2opy wheel is installed)

ALL = ["CSAIL", "M3500", "M3500a", "M3500b", "MIT", "city10000", "dlr", "intel", "intel_carlone",
       "intel_g2o", "intel_slamcourse", "kitti_00", "kitti_02", "manhattan", "manhattanOlson3500",
       "ring", "simulation-pose-pose"]


def flatsam_default(flatsam: Path, src: Path, out: Path, extra: list[str]) -> dict:
    cmd = [str(flatsam), "solve", str(src), "--json", "-q", "-o", str(out), *extra]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        return {"failed": proc.stderr.strip()[-300:]}
    r = c._parse_json_stdout(proc.stdout)
    r["whole_seconds"] = r["load_seconds"] + r["solve_seconds"]
    return r


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=c.DEFAULT_DATA)
    ap.add_argument("--datasets", default=",".join(ALL))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--flatsam", type=Path, default=c.DEFAULT_FLATSAM)
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory(prefix="flatsam-defaults-") as tmp:
        work = Path(tmp)
        for name in [d for d in args.datasets.split(",") if d]:
            src = args.data / f"{name}.g2o"
            if not src.exists():
                print(f"[{name}] skipped: {src} not found", file=sys.stderr)
                continue
            g = c.read_g2o(src)
            vertices = g.vertices or c.odometry_chain(g)
            p = c.build_problem(name, g, vertices, "vertices", c.points_from_observations(g, vertices))
            runner = c.GtsamRunner(p, "lm")
            peer = g2o_peer.G2oRunner(p, g, vertices) if g2o_peer.available() and not g.points else None
            ours, theirs, g2o_runs = [], [], []
            for _ in range(args.repeats):
                theirs.append(runner.run())
                if peer is not None:
                    g2o_runs.append(peer.run())
                ours.append(flatsam_default(args.flatsam, src, work / f"{name}.out.g2o", []))
            glob = flatsam_default(args.flatsam, src, work / f"{name}.global.g2o", ["--global"])
            ok_o = [r for r in ours if "failed" not in r]
            ok_t = [r for r in theirs if r]
            fe = ok_o[0]["final_error"] if ok_o else None
            ge = ok_t[0]["final_error"] if ok_t else None
            oe = g2o_runs[0]["final_error"] if g2o_runs else None
            candidates = [x for x in (fe, ge, oe, glob.get("final_error")) if x is not None]
            best = min(candidates) if candidates else None
            ft = c.median([r["whole_seconds"] for r in ok_o])
            gt = c.median([r["optimize_seconds"] for r in ok_t])
            row = {
                "dataset": name, "poses": p.poses, "best": best,
                "flatsam": fe, "flatsam_init": ok_o[0].get("init") if ok_o else None,
                "flatsam_it": ok_o[0].get("iterations") if ok_o else None, "flatsam_s": ft,
                "gtsam": ge, "gtsam_it": ok_t[0]["iterations"] if ok_t else None, "gtsam_s": gt,
                "g2o": oe, "g2o_it": g2o_runs[0]["iterations"] if g2o_runs else None,
                "g2o_s": c.median([r["optimize_seconds"] for r in g2o_runs]) if g2o_runs else None,
            }
            rows.append(row)
            print(f"[{name}] flatsam {fe} in {ft}, gtsam {ge} in {gt}, best {best}", file=sys.stderr)

    def reached(x, best):
        return x is not None and best is not None and x <= best * (1 + 1e-6)

    def ratio(a, b):
        return "-" if not a or not b else f"{a / b:.2f}"

    print("| graph | poses | best known | flatsam default (start, it.) | reached | GTSAM LM (it.) | reached "
          "| g2o GN (it.) | reached | flatsam whole solve (ms) | GTSAM optimize (ms) | g2o optimize (ms) "
          "| ratio to GTSAM | ratio to g2o |")
    print("|---|---:|---:|---|---|---|---|---|---|---:|---:|---:|---:|---:|")
    for r in rows:
        yes = lambda x: "yes" if reached(x, r["best"]) else "no"  # noqa: E731
        print(f"| {r['dataset']} | {r['poses']} | {c.fmt_err(r['best'])} | {c.fmt_err(r['flatsam'])} "
              f"({r['flatsam_init']}, {r['flatsam_it']}) | {yes(r['flatsam'])} "
              f"| {c.fmt_err(r['gtsam'])} ({r['gtsam_it']}) | {yes(r['gtsam'])} "
              f"| {c.fmt_err(r['g2o'])} ({r['g2o_it']}) | {yes(r['g2o']) if r['g2o_it'] else '-'} "
              f"| {c.fmt_ms(r['flatsam_s'])} | {c.fmt_ms(r['gtsam_s'])} | {c.fmt_ms(r['g2o_s'])} "
              f"| {ratio(r['flatsam_s'], r['gtsam_s'])} | {ratio(r['flatsam_s'], r['g2o_s'])} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
