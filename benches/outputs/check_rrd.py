"""Read a Rerun recording flatsam wrote with the Rerun SDK's own reader (rerun-sdk 0.36.3, the
version flatsam records with), and check what the viewer would show: the entities, the rows per
entity and their timelines, and, for a mapping run, a robot pose and a scan per scan.

    benches/outputs/setup.sh                   # once
    benches/outputs/.venv/bin/python benches/outputs/check_rrd.py FILE.rrd [--scans N] [--json]
"""
import json
import sys

import rerun.experimental as ex

MAPPING = ["/world/map", "/world/trajectory", "/world/keyframes", "/world/edges/odometry",
           "/world/edges/scan_match", "/world/edges/loop_closure", "/world/robot",
           "/world/robot/laser", "/world/robot/laser/scan"]


def check(path, scans=None):
    reader = ex.RrdReader(path)
    recordings = reader.recordings()
    rows, timelines, static = {}, {}, {}
    try:
        stream = reader.store().stream()
    except RuntimeError:  # a viewer's --save file has no footer: read it whole
        stream = reader.stream()
    for c in stream.to_chunks():
        e = str(c.entity_path)
        rows[e] = rows.get(e, 0) + c.num_rows
        timelines.setdefault(e, set()).update(c.timeline_names)
        static[e] = c.is_static
    problems = []
    app = recordings[0].application_id if recordings else None
    if app in ("flatsam slam", "flatsam scan-odometry"):
        for e in MAPPING:
            if e not in rows:
                problems.append(f"missing {e}")
        if rows.get("/world/robot") != rows.get("/world/robot/laser/scan"):
            problems.append("a robot pose per scan expected")
        if "stamp" not in timelines.get("/world/robot", set()):
            problems.append("/world/robot is not on stamp")
        if scans is not None and rows.get("/world/robot") != scans:
            problems.append(f"{rows.get('/world/robot')} robot poses for {scans} scans")
    if app == "flatsam solve":
        for e in ["/world/graph/poses", "/solve/error"]:
            if e not in rows:
                problems.append(f"missing {e}")
    return {
        "file": path,
        "application": app,
        "rows": rows,
        "timelines": {k: sorted(v) for k, v in timelines.items()},
        "problems": problems,
    }


def main():
    args = sys.argv[1:]
    scans = None
    if "--scans" in args:
        i = args.index("--scans")
        scans = int(args[i + 1])
        del args[i:i + 2]
    files = [a for a in args if not a.startswith("--")]
    if len(files) != 1:
        sys.exit(__doc__)
    r = check(files[0], scans)
    if "--json" in args:
        print(json.dumps(r))
    else:
        for k, v in r.items():
            print(f"{k:12} {v}")
    sys.exit(1 if r["problems"] else 0)


if __name__ == "__main__":
    main()
