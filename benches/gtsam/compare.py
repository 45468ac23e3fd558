#!/usr/bin/env python3
"""Side-by-side batch benchmark: flatsam vs GTSAM 4.3.0 on 2D (SE(2)) pose graphs.

Point landmarks are supported too: VERTEX_XY vertices and EDGE_SE2_XY edges
(residual R_i^T (l_j - t_i) - z, a CustomFactor with analytic Jacobians).
Pose id i is GTSAM key symbol('x', i), point id j is symbol('l', j), as in flatsam.

For every dataset both sides start from the same initial values: flatsam writes
its initial guess (``flatsam solve IN --max-iterations 0 -o INIT.g2o``) and both
sides then solve INIT.g2o.  Files without VERTEX_SE2 lines are initialised by
flatsam (spanning tree), so reading INIT.g2o is what keeps the start identical.

The error reported for both sides is GTSAM's convention: 0.5 * sum of squared
whitened residuals of the EDGE_SE2 factors, with the BetweenFactor<Pose2>
residual Logmap(z^-1 * xi^-1 * xj), plus those of the EDGE_SE2_XY factors.  The gauge prior that GTSAM needs on the
first pose is not part of the reported error.

Run through run.sh (which installs the venv and builds flatsam), or directly
with the venv's python.  ``--gtsam-only`` runs the GTSAM half alone, starting
from the input file's own vertices (or, for files without vertices, from the
chained odometry edges i -> i+1, as the reference results were made).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import gtsam

REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_DATASETS = ["intel", "CSAIL", "manhattan", "kitti_00", "kitti_02", "city10000", "M3500", "ring"]
DEFAULT_DATA = REPO_ROOT.parent / "shared" / "data" / "g2o"
DEFAULT_REFERENCE = REPO_ROOT.parent / "shared" / "reference" / "gtsam-4.3.0.json"
DEFAULT_FLATSAM = REPO_ROOT / "target" / "release" / "flatsam"
METHODS = ["lm", "gn", "dogleg"]

# Stopping rule, the same on both sides.
REL_TOL = 1e-5
ABS_TOL = 1e-5
MAX_ITERATIONS = 100
GAUGE_SIGMA = 1e-6
# flatsam passes the error check when its final error <= GTSAM's * (1 + ERROR_SLACK).
ERROR_SLACK = 1e-6


# --------------------------------------------------------------------------- g2o


@dataclass
class Edge:
    i: int
    j: int
    meas: tuple[float, float, float]
    info: np.ndarray  # 3x3, order (x, y, theta)


@dataclass
class PointEdge:
    i: int  # pose id
    j: int  # point id
    meas: tuple[float, float]  # the point in the pose's frame
    info: np.ndarray  # 2x2, order (x, y)


@dataclass
class PoseGraph:
    vertices: dict[int, tuple[float, float, float]] = field(default_factory=dict)  # insertion = file order
    edges: list[Edge] = field(default_factory=list)
    points: dict[int, tuple[float, float]] = field(default_factory=dict)  # VERTEX_XY, file order
    point_edges: list[PointEdge] = field(default_factory=list)  # EDGE_SE2_XY
    fixed: list[int] = field(default_factory=list)
    skipped: dict[str, int] = field(default_factory=dict)


def read_g2o(path: Path) -> PoseGraph:
    """Minimal reader for VERTEX_SE2 / EDGE_SE2 / VERTEX_XY / EDGE_SE2_XY / FIX lines.

    Written here rather than using gtsam.readG2o so that nothing is dropped or
    reordered: duplicate edges and edges with from > to are kept as they are.
    Whitespace runs and blank lines are tolerated (the kitti files have both).
    """
    g = PoseGraph()
    with open(path, "r", encoding="ascii", errors="replace") as fh:
        for lineno, line in enumerate(fh, 1):
            tok = line.split()
            if not tok or tok[0].startswith("#"):
                continue
            tag = tok[0]
            try:
                if tag == "VERTEX_SE2":
                    vid = int(tok[1])
                    if vid in g.vertices:
                        raise ValueError(f"duplicate vertex {vid}")
                    g.vertices[vid] = (float(tok[2]), float(tok[3]), float(tok[4]))
                elif tag == "EDGE_SE2":
                    if len(tok) < 12:
                        raise ValueError("EDGE_SE2 needs 2 ids, 3 measurement and 6 information values")
                    i, j = int(tok[1]), int(tok[2])
                    dx, dy, dth = (float(t) for t in tok[3:6])
                    i11, i12, i13, i22, i23, i33 = (float(t) for t in tok[6:12])
                    info = np.array([[i11, i12, i13], [i12, i22, i23], [i13, i23, i33]])
                    g.edges.append(Edge(i, j, (dx, dy, dth), info))
                elif tag == "VERTEX_XY":
                    vid = int(tok[1])
                    if vid in g.points:
                        raise ValueError(f"duplicate point vertex {vid}")
                    g.points[vid] = (float(tok[2]), float(tok[3]))
                elif tag == "EDGE_SE2_XY":
                    if len(tok) < 8:
                        raise ValueError("EDGE_SE2_XY needs 2 ids, 2 measurement and 3 information values")
                    i, j = int(tok[1]), int(tok[2])
                    dx, dy = float(tok[3]), float(tok[4])
                    i11, i12, i22 = (float(t) for t in tok[5:8])
                    g.point_edges.append(PointEdge(i, j, (dx, dy), np.array([[i11, i12], [i12, i22]])))
                elif tag == "FIX":
                    g.fixed.extend(int(t) for t in tok[1:])
                else:
                    g.skipped[tag] = g.skipped.get(tag, 0) + 1
            except (ValueError, IndexError) as exc:
                raise ValueError(f"{path}:{lineno}: {exc}: {line.strip()!r}") from None
    return g


def odometry_chain(g: PoseGraph) -> dict[int, tuple[float, float, float]]:
    """Initial guess from chaining the edges k-1 -> k (or k -> k-1, inverted) from the origin.

    Only used by --gtsam-only for files without vertices (that is how the
    reference results were initialised); the real comparison uses flatsam's INIT.g2o.
    """
    ids = sorted({e.i for e in g.edges} | {e.j for e in g.edges})
    if ids != list(range(ids[0], ids[0] + len(ids))):
        raise ValueError("odometry chain needs consecutive vertex ids")
    fwd: dict[int, gtsam.Pose2] = {}
    for e in g.edges:
        z = gtsam.Pose2(*e.meas)
        if e.j == e.i + 1 and e.j not in fwd:
            fwd[e.j] = z
    for e in g.edges:
        if e.i == e.j + 1 and e.i not in fwd:
            fwd[e.i] = gtsam.Pose2(*e.meas).inverse()
    pose = gtsam.Pose2()
    out = {ids[0]: (0.0, 0.0, 0.0)}
    for k in ids[1:]:
        if k not in fwd:
            raise ValueError(f"no odometry edge between {k - 1} and {k}")
        pose = pose.compose(fwd[k])
        out[k] = (pose.x(), pose.y(), pose.theta())
    return out


# ------------------------------------------------------------------------- GTSAM


def pose_key(i: int) -> int:
    """GTSAM key of pose id i: symbol('x', i), the same naming as flatsam's x_i."""
    return gtsam.symbol("x", i)


def point_key(j: int) -> int:
    """GTSAM key of point id j: symbol('l', j), so point ids never collide with pose ids."""
    return gtsam.symbol("l", j)


def pose_point_residual(pose: gtsam.Pose2, point: np.ndarray, z: np.ndarray, H=None) -> np.ndarray:
    """EDGE_SE2_XY residual R^T (l - t) - z, the point seen in the pose's frame minus the measurement.

    When H is a list, H[0] (2x3) and H[1] (2x2) get the Jacobians with respect to
    GTSAM's Pose2 retraction pose * Expmap(v), v = (vx, vy, omega) (checked at run time in
    check_conventions), and the Point2 retraction l + d.  With q = R^T (l - t), to first
    order q(pose * Exp(v)) = q - (vx, vy) + omega * (qy, -qx), and dq/dl = R^T.
    """
    c, s = math.cos(pose.theta()), math.sin(pose.theta())
    dx, dy = float(point[0]) - pose.x(), float(point[1]) - pose.y()
    qx, qy = c * dx + s * dy, -s * dx + c * dy
    if H is not None:
        H[0] = np.array([[-1.0, 0.0, qy], [0.0, -1.0, -qx]])
        H[1] = np.array([[c, s], [-s, c]])
    return np.array([qx - z[0], qy - z[1]])


def pose_point_factor(i: int, j: int, meas, info: np.ndarray) -> gtsam.CustomFactor:
    """GTSAM factor for one EDGE_SE2_XY (this wheel has no PoseToPointFactor2D)."""
    z = np.array(meas, dtype=float)

    def error_func(this: gtsam.CustomFactor, values: gtsam.Values, H) -> np.ndarray:
        keys = this.keys()
        return pose_point_residual(values.atPose2(keys[0]), values.atPoint2(keys[1]), z, H)

    noise = gtsam.noiseModel.Gaussian.Information(info)
    return gtsam.CustomFactor(noise, [pose_key(i), point_key(j)], error_func)


def points_from_observations(g: PoseGraph, vertices: dict) -> dict[int, tuple[float, float]]:
    """--gtsam-only: the file's VERTEX_XY, and for points without one, the first observation."""
    out = dict(g.points)
    for e in g.point_edges:
        if e.j not in out and e.i in vertices:
            p = gtsam.Pose2(*vertices[e.i]).transformFrom(np.array(e.meas, dtype=float))
            out[e.j] = (float(p[0]), float(p[1]))
    return out


@dataclass
class Problem:
    name: str
    poses: int
    edges: int
    init_source: str
    graph: gtsam.NonlinearFactorGraph  # between + pose-point factors + gauge prior (what is optimised)
    between: gtsam.NonlinearFactorGraph  # between + pose-point factors only (what is reported)
    initial: gtsam.Values
    gauge_ids: list[int]
    points: int = 0
    point_edges: int = 0


def build_problem(name: str, g: PoseGraph, vertices: dict, init_source: str,
                  points: dict | None = None) -> Problem:
    points = g.points if points is None else points
    missing = {e.i for e in g.edges} | {e.j for e in g.edges} | {e.i for e in g.point_edges}
    missing -= vertices.keys()
    if missing:
        raise ValueError(f"{name}: edges reference {len(missing)} vertices without an initial value, "
                         f"e.g. {sorted(missing)[:5]}")
    missing = {e.j for e in g.point_edges} - points.keys()
    if missing:
        raise ValueError(f"{name}: EDGE_SE2_XY edges reference {len(missing)} points without an initial value, "
                         f"e.g. {sorted(missing)[:5]}")
    between = gtsam.NonlinearFactorGraph()
    for e in g.edges:
        noise = gtsam.noiseModel.Gaussian.Information(e.info)
        between.add(gtsam.BetweenFactorPose2(pose_key(e.i), pose_key(e.j), gtsam.Pose2(*e.meas), noise))
    for e in g.point_edges:
        between.add(pose_point_factor(e.i, e.j, e.meas, e.info))
    graph = gtsam.NonlinearFactorGraph()
    graph.push_back(between)
    # Gauge: a tight prior (sigma 1e-6) on the FIX vertices if the file names any,
    # else on the first pose vertex in file order.  Excluded from the reported error.
    gauge_ids = list(dict.fromkeys(g.fixed)) or [next(iter(vertices))]
    for vid in gauge_ids:
        if vid in vertices:
            graph.add(gtsam.PriorFactorPose2(pose_key(vid), gtsam.Pose2(*vertices[vid]),
                                             gtsam.noiseModel.Isotropic.Sigma(3, GAUGE_SIGMA)))
        elif vid in points:
            graph.add(gtsam.PriorFactorPoint2(point_key(vid), np.array(points[vid], dtype=float),
                                              gtsam.noiseModel.Isotropic.Sigma(2, GAUGE_SIGMA)))
        else:
            raise ValueError(f"{name}: FIX names unknown vertex {vid}")
    initial = gtsam.Values()
    for vid, (x, y, th) in vertices.items():
        initial.insert(pose_key(vid), gtsam.Pose2(x, y, th))
    for vid, (x, y) in points.items():
        initial.insert(point_key(vid), np.array([x, y], dtype=float))
    return Problem(name, len(vertices), len(g.edges), init_source, graph, between, initial, gauge_ids,
                   points=len(points), point_edges=len(g.point_edges))


_GTSAM_CLASSES = {
    "lm": (gtsam.LevenbergMarquardtParams, gtsam.LevenbergMarquardtOptimizer),
    "gn": (gtsam.GaussNewtonParams, gtsam.GaussNewtonOptimizer),
    "dogleg": (gtsam.DoglegParams, gtsam.DoglegOptimizer),
}


def _is_indeterminant(exc: Exception) -> bool:
    # GTSAM's message says "Indeterminate linear system"; the class is IndeterminantLinearSystemException.
    return "indetermin" in str(exc).lower()


def _one_line(exc: Exception) -> str:
    return f"{type(exc).__name__}: " + " ".join(str(exc).split())[:200]


def gtsam_once(p: Problem, method: str, qr: bool) -> dict:
    params_cls, opt_cls = _GTSAM_CLASSES[method]
    params = params_cls()
    params.setRelativeErrorTol(REL_TOL)
    params.setAbsoluteErrorTol(ABS_TOL)
    params.setMaxIterations(MAX_ITERATIONS)
    if qr:
        params.setLinearSolverType("MULTIFRONTAL_QR")
    # Constructing the optimizer is outside the timed region.  Note that GTSAM's
    # constructor already evaluates the error at the initial values, so that one
    # error evaluation is not in the timed optimize(); every per-iteration
    # linearisation, elimination and error evaluation is.  Done the same way for
    # every dataset and method.
    optimizer = opt_cls(p.graph, p.initial, params)
    t0 = time.perf_counter()
    result = optimizer.optimize()
    seconds = time.perf_counter() - t0
    iterations = optimizer.iterations()
    return {
        "final_error": p.between.error(result),
        "final_error_with_prior": p.graph.error(result),
        "iterations": iterations,
        "stop_reason": "max_iterations" if iterations >= MAX_ITERATIONS else "converged",
        "optimize_seconds": seconds,
        "linear_solver": "MULTIFRONTAL_QR" if qr else params.getLinearSolverType(),
    }


class GtsamRunner:
    """Runs one (problem, method); switches to QR for good once Cholesky raises."""

    def __init__(self, p: Problem, method: str, force_qr: bool = False):
        self.p, self.method, self.qr = p, method, force_qr
        self.cholesky_error: str | None = None
        self.failed: str | None = None

    def run(self) -> dict | None:
        if self.failed:
            return None
        try:
            return gtsam_once(self.p, self.method, self.qr)
        except Exception as exc:  # noqa: BLE001 - GTSAM raises RuntimeError subclasses
            if self.qr or not _is_indeterminant(exc):
                self.failed = _one_line(exc)
                return None
            self.cholesky_error = _one_line(exc)
            self.qr = True
        try:
            return gtsam_once(self.p, self.method, True)
        except Exception as exc:  # noqa: BLE001
            self.failed = _one_line(exc)
            return None


# ----------------------------------------------------------------------- flatsam


def flatsam_init(flatsam: Path, src: Path, dst: Path) -> None:
    # the file's own vertices (or the spanning tree), as GTSAM is given them: not `solve`'s
    # default start, which may be the chordal estimate
    cmd = [str(flatsam), "solve", str(src), "--init", "auto", "--max-iterations", "0", "-o", str(dst)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0 or not dst.exists():
        what = f"exited {proc.returncode}" if proc.returncode else f"did not write {dst}"
        raise RuntimeError(f"{' '.join(cmd)} {what}: {proc.stderr.strip()[-500:]}")


def _parse_json_stdout(text: str) -> dict:
    text = text.strip()
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        for line in reversed(text.splitlines()):
            if line.lstrip().startswith("{"):
                return json.loads(line)
        raise


def flatsam_once(flatsam: Path, init: Path, method: str, out: Path) -> dict:
    cmd = [str(flatsam), "solve", str(init), "--init", "vertices", "--optimizer", method,
           "--rel-tol", repr(REL_TOL), "--abs-tol", repr(ABS_TOL),
           "--max-iterations", str(MAX_ITERATIONS), "--json", "-o", str(out)]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        return {"failed": f"exit {proc.returncode}: {proc.stderr.strip()[-500:]}", "process_seconds": wall}
    try:
        report = _parse_json_stdout(proc.stdout)
    except json.JSONDecodeError as exc:
        return {"failed": f"stdout is not JSON ({exc}): {proc.stdout[:300]!r}", "process_seconds": wall}
    report["process_seconds"] = wall
    return report


def reevaluate(p: Problem, out: Path) -> float | None:
    """GTSAM's error of flatsam's written solution (a cross-check of flatsam's own number)."""
    try:
        g = read_g2o(out)
        values = gtsam.Values()
        for vid, (x, y, th) in g.vertices.items():
            values.insert(pose_key(vid), gtsam.Pose2(x, y, th))
        for vid, (x, y) in g.points.items():
            values.insert(point_key(vid), np.array([x, y], dtype=float))
        return p.between.error(values)
    except Exception:  # noqa: BLE001 - missing vertices, unreadable file: just no cross-check
        return None


# ------------------------------------------------------------------- conventions


def check_conventions() -> dict:
    """Find out (rather than assume) what this GTSAM build's Pose2 retraction is."""
    rng = np.random.default_rng(12345)
    d_exp = d_naive = d_local = 0.0
    for _ in range(1000):
        p = gtsam.Pose2(*rng.normal(size=3))
        q = gtsam.Pose2(*rng.normal(size=3))
        v = rng.normal(size=3)
        r = p.retract(v).matrix()
        d_exp = max(d_exp, float(np.abs(r - p.compose(gtsam.Pose2.Expmap(v)).matrix()).max()))
        d_naive = max(d_naive, float(np.abs(r - p.compose(gtsam.Pose2(*v)).matrix()).max()))
        d_local = max(d_local, float(np.abs(p.localCoordinates(q) - gtsam.Pose2.Logmap(p.between(q))).max()))
    if d_exp <= 1e-12:
        retraction = "exponential map: Pose2.retract(v) == pose * Pose2.Expmap(v)"
    elif d_naive <= 1e-12:
        retraction = "not the exponential map: Pose2.retract(v) == pose * Pose2(v[0], v[1], v[2])"
    else:
        retraction = "neither pose * Expmap(v) nor pose * Pose2(v)"
    # Residual convention of BetweenFactorPose2: Logmap(z^-1 * xi^-1 * xj).
    xi, xj, z = gtsam.Pose2(0.3, -1.2, 2.9), gtsam.Pose2(-0.7, 0.4, -2.8), gtsam.Pose2(0.5, 0.1, 0.6)
    vals = gtsam.Values()
    vals.insert(0, xi)
    vals.insert(1, xj)
    f = gtsam.BetweenFactorPose2(0, 1, z, gtsam.noiseModel.Unit.Create(3))
    d_res = float(np.abs(f.unwhitenedError(vals) - gtsam.Pose2.Logmap(z.between(xi.between(xj)))).max())
    # EDGE_SE2_XY factor: residual vs Pose2.transformTo, and the analytic Jacobians vs central
    # differences through pose.retract(v) and point + d.
    d_pp_res = d_pp_jac = 0.0
    eps = 1e-6
    for _ in range(200):
        pose = gtsam.Pose2(*rng.normal(size=3))
        pt, zz = rng.normal(size=2) * 3, rng.normal(size=2)
        H = [None, None]
        r = pose_point_residual(pose, pt, zz, H)
        d_pp_res = max(d_pp_res, float(np.abs(r - (pose.transformTo(pt) - zz)).max()))
        num0 = np.column_stack([(pose_point_residual(pose.retract(eps * e), pt, zz)
                                 - pose_point_residual(pose.retract(-eps * e), pt, zz)) / (2 * eps)
                                for e in np.eye(3)])
        num1 = np.column_stack([(pose_point_residual(pose, pt + eps * e, zz)
                                 - pose_point_residual(pose, pt - eps * e, zz)) / (2 * eps)
                                for e in np.eye(2)])
        d_pp_jac = max(d_pp_jac, float(np.abs(H[0] - num0).max()), float(np.abs(H[1] - num1).max()))
    return {
        "pose_point_residual_max_abs_diff_vs_transformTo": d_pp_res,
        "pose_point_jacobians_max_abs_diff_vs_numeric": d_pp_jac,
        "gtsam_pose2_retract": retraction,
        "max_abs_diff_retract_vs_expmap": d_exp,
        "max_abs_diff_retract_vs_pose2_of_v": d_naive,
        "max_abs_diff_localCoordinates_vs_logmap": d_local,
        "between_residual_is_logmap": d_res <= 1e-12,
        "max_abs_diff_between_residual_vs_logmap": d_res,
    }


# -------------------------------------------------------------------------- main


def median(xs):
    xs = [x for x in xs if x is not None]
    return statistics.median(xs) if xs else None


def fmt_err(x) -> str:
    return "-" if x is None else f"{x:.10g}"


def fmt_ms(s) -> str:
    return "-" if s is None else f"{1e3 * s:.2f}"


def summarise_runs(runs: list[dict], time_key: str) -> dict:
    ok = [r for r in runs if r and "failed" not in r]
    if not ok:
        return {}
    first = ok[0]
    errs = [r.get("final_error") for r in ok]
    iters = [r.get("iterations") for r in ok]
    return {
        "final_error": first.get("final_error"),
        "iterations": first.get("iterations"),
        "stop_reason": first.get("stop_reason"),
        "median_seconds": median([r.get(time_key) for r in ok]),
        "runs": len(ok),
        "deterministic": len(set(errs)) == 1 and len(set(iters)) == 1,
    }


def load_reference(path: Path) -> dict:
    try:
        return json.loads(path.read_text())["datasets"]
    except (OSError, ValueError, KeyError):
        return {}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA, help="folder of DATASET.g2o files (default: %(default)s)")
    ap.add_argument("--datasets", default=",".join(DEFAULT_DATASETS), help="comma-separated names (default: %(default)s)")
    ap.add_argument("--methods", default=",".join(METHODS), help="comma-separated subset of lm,gn,dogleg")
    ap.add_argument("--repeats", type=int, default=5, help="timed runs per side and method (default: %(default)s)")
    ap.add_argument("--flatsam", type=Path, default=DEFAULT_FLATSAM, help="flatsam binary (default: %(default)s)")
    ap.add_argument("--json-out", type=Path, help="write the raw results here")
    ap.add_argument("--work-dir", type=Path, help="keep INIT/OUT files here instead of a temporary folder")
    ap.add_argument("--gtsam-only", action="store_true",
                    help="run only GTSAM, from the input file's vertices (odometry chain if it has none)")
    ap.add_argument("--force-qr", action="store_true", help="GTSAM: use MULTIFRONTAL_QR from the start")
    ap.add_argument("--reference", type=Path, default=DEFAULT_REFERENCE,
                    help="GTSAM reference JSON for --gtsam-only (default: %(default)s)")
    args = ap.parse_args(argv)

    datasets = [d for d in args.datasets.split(",") if d]
    methods = [m for m in args.methods.split(",") if m]
    bad = [m for m in methods if m not in METHODS]
    if bad or args.repeats < 1:
        ap.error(f"unknown methods {bad}" if bad else "--repeats must be >= 1")
    flatsam = args.flatsam if args.flatsam.is_absolute() else Path.cwd() / args.flatsam
    if not args.gtsam_only and not os.access(flatsam, os.X_OK):
        ap.error(f"flatsam binary not found at {flatsam} (build it, pass --flatsam, or use --gtsam-only)")

    conventions = check_conventions()
    from importlib.metadata import version as pkg_version
    meta = {
        "gtsam_version": pkg_version("gtsam"),
        "numpy_version": np.__version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "stopping_rule": {"relative_error_tol": REL_TOL, "absolute_error_tol": ABS_TOL, "max_iterations": MAX_ITERATIONS},
        "gauge": f"PriorFactorPose2 sigma {GAUGE_SIGMA} on the first vertex (or FIX vertices); excluded from reported errors",
        "repeats": args.repeats,
        "mode": "gtsam-only" if args.gtsam_only else "side-by-side",
        "flatsam": None if args.gtsam_only else str(flatsam),
        "conventions": conventions,
    }
    results = []
    failures = 0
    tmp = None
    if args.work_dir:
        work = args.work_dir
        work.mkdir(parents=True, exist_ok=True)
    else:
        tmp = tempfile.TemporaryDirectory(prefix="flatsam-gtsam-")
        work = Path(tmp.name)

    try:
        for name in datasets:
            src = args.data / f"{name}.g2o"
            if not src.exists():
                print(f"[{name}] skipped: {src} not found", file=sys.stderr)
                continue
            original = read_g2o(src)
            if args.gtsam_only:
                init_path = src
                g = original
                if g.vertices:
                    vertices, init_source = g.vertices, "vertices"
                else:
                    vertices, init_source = odometry_chain(g), "odometry_chain"
                points = points_from_observations(g, vertices)
                if len(points) > len(g.points):
                    init_source += " (points: first observation)"
            else:
                init_path = work / f"{name}.init.g2o"
                try:
                    flatsam_init(flatsam, src, init_path)
                except RuntimeError as exc:
                    print(f"[{name}] skipped: {exc}", file=sys.stderr)
                    failures += 1
                    continue
                g = read_g2o(init_path)
                vertices, init_source = g.vertices, "flatsam INIT.g2o"
                points = g.points
                if len(g.edges) != len(original.edges):
                    print(f"[{name}] WARNING: INIT.g2o has {len(g.edges)} edges, input has {len(original.edges)}",
                          file=sys.stderr)
                if len(g.point_edges) != len(original.point_edges):
                    print(f"[{name}] WARNING: INIT.g2o has {len(g.point_edges)} EDGE_SE2_XY edges, input has "
                          f"{len(original.point_edges)}", file=sys.stderr)
                if original.points and len(g.points) != len(original.points):
                    print(f"[{name}] WARNING: INIT.g2o has {len(g.points)} VERTEX_XY, input has "
                          f"{len(original.points)}", file=sys.stderr)
                if original.vertices and len(g.vertices) != len(original.vertices):
                    print(f"[{name}] WARNING: INIT.g2o has {len(g.vertices)} vertices, input has "
                          f"{len(original.vertices)}", file=sys.stderr)
            if g.skipped:
                print(f"[{name}] ignored lines: {g.skipped}", file=sys.stderr)
            p = build_problem(name, g, vertices, init_source, points)
            initial_error = p.between.error(p.initial)
            landmarks = f" + {p.points} points, {p.point_edges} EDGE_SE2_XY" if p.points or p.point_edges else ""
            print(f"[{name}] {p.poses} poses, {p.edges} edges{landmarks}, init from {init_source}, "
                  f"initial error {initial_error:.10g}", file=sys.stderr)

            runners = {m: GtsamRunner(p, m, args.force_qr) for m in methods}
            raw = {m: {"gtsam": [], "flatsam": []} for m in methods}
            for rep in range(args.repeats):
                for m in methods:
                    raw[m]["gtsam"].append(runners[m].run())
                    if not args.gtsam_only:
                        out = work / f"{name}.{m}.out.g2o"
                        r = flatsam_once(flatsam, init_path, m, out)
                        if rep == 0 and "failed" not in r:
                            r["final_error_reevaluated_by_gtsam"] = reevaluate(p, out)
                        raw[m]["flatsam"].append(r)
            for m in methods:
                gs = summarise_runs(raw[m]["gtsam"], "optimize_seconds")
                fs = summarise_runs(raw[m]["flatsam"], "solve_seconds")
                fs_wall = median([r.get("process_seconds") for r in raw[m]["flatsam"] if "failed" not in r])
                fl_ok = [r for r in raw[m]["flatsam"] if "failed" not in r]
                row = {
                    "dataset": name, "poses": p.poses, "edges": p.edges, "method": m,
                    "points": p.points, "point_edges": p.point_edges,
                    "init": init_source, "initial_error": initial_error, "gauge_ids": p.gauge_ids,
                    "gtsam": gs, "gtsam_qr": runners[m].qr,
                    "gtsam_cholesky_error": runners[m].cholesky_error, "gtsam_failed": runners[m].failed,
                    "gtsam_runs": raw[m]["gtsam"],
                }
                if not args.gtsam_only:
                    fails = [r["failed"] for r in raw[m]["flatsam"] if "failed" in r]
                    row.update({
                        "flatsam": fs, "flatsam_process_median_seconds": fs_wall,
                        "flatsam_failed": fails[0] if fails else None,
                        "flatsam_reported_initial_error": fl_ok[0].get("initial_error") if fl_ok else None,
                        "flatsam_final_error_reevaluated_by_gtsam":
                            fl_ok[0].get("final_error_reevaluated_by_gtsam") if fl_ok else None,
                        "flatsam_load_seconds_median": median([r.get("load_seconds") for r in fl_ok]),
                        "flatsam_runs": raw[m]["flatsam"],
                    })
                results.append(row)
                print(f"[{name}] {m}: gtsam {fmt_err(gs.get('final_error'))} ({gs.get('iterations')} it, "
                      f"{fmt_ms(gs.get('median_seconds'))} ms{', qr' if runners[m].qr else ''})"
                      + ("" if args.gtsam_only else
                         f"; flatsam {fmt_err(fs.get('final_error'))} ({fs.get('iterations')} it, "
                         f"{fmt_ms(fs.get('median_seconds'))} ms)"), file=sys.stderr)
    finally:
        if tmp is not None:
            tmp.cleanup()

    print_report(results, meta, args, load_reference(args.reference) if args.gtsam_only else {})
    if args.json_out:
        args.json_out.parent.mkdir(parents=True, exist_ok=True)
        args.json_out.write_text(json.dumps({"meta": meta, "results": results}, indent=1, default=str))
        print(f"\nraw results written to {args.json_out}", file=sys.stderr)
    return 1 if failures else 0


def size_cells(row) -> str:
    """The poses and edges cells; landmark files show e.g. `3297 + 576 pts | 3296 + 14309 xy`."""
    if not row.get("points") and not row.get("point_edges"):
        return f"{row['poses']} | {row['edges']}"
    return f"{row['poses']} + {row['points']} pts | {row['edges']} + {row['point_edges']} xy"


def method_label(row) -> str:
    return row["method"] + (" (qr)" if row["gtsam_qr"] else "")


def print_report(results: list[dict], meta: dict, args, reference: dict) -> None:
    conv = meta["conventions"]
    print(f"\nGTSAM {meta['gtsam_version']} (Python wheel) vs flatsam; stopping rule: relative and absolute "
          f"error decrease < {REL_TOL:g} or {MAX_ITERATIONS} iterations; medians of {args.repeats} runs, "
          f"sides alternated. Errors: 0.5*sum of squared whitened between-factor residuals"
          f"{' (and EDGE_SE2_XY residuals)' if any(r.get('point_edges') for r in results) else ''}"
          f", gauge prior excluded.\n")
    if args.gtsam_only:
        print("| dataset | poses | edges | init | method | initial error | GTSAM final error | GTSAM iters "
              "| stop | GTSAM median optimize (ms) | reference error | rel. diff |")
        print("|---|---:|---:|---|---|---:|---:|---:|---|---:|---:|---:|")
        for r in results:
            gs = r["gtsam"]
            ref_entry = reference.get(r["dataset"], {})
            key = r["method"] + ("-qr" if r["gtsam_qr"] else "")
            ref_key = next((k for k in (key, r["method"], r["method"] + "-qr") if k in ref_entry), None)
            ref_err = ref_entry[ref_key].get("final_error") if ref_key else None
            ref_txt = ("failed" if ref_key and ref_entry[ref_key].get("failed") else fmt_err(ref_err)) \
                + (f" ({ref_key})" if ref_key and ref_key != key else "")
            err = gs.get("final_error")
            rel = "-" if ref_err is None or err is None else f"{(err - ref_err) / ref_err:+.1e}"
            print(f"| {r['dataset']} | {size_cells(r)} | {r['init']} | {method_label(r)} "
                  f"| {fmt_err(r['initial_error'])} | {fmt_err(err) if err is not None else 'FAILED'} "
                  f"| {gs.get('iterations', '-')} | {gs.get('stop_reason', '-')} | {fmt_ms(gs.get('median_seconds'))} "
                  f"| {ref_txt} | {rel} |")
    else:
        print("| dataset | poses | edges | method | GTSAM final error | GTSAM iters | flatsam final error "
              "| flatsam iters | GTSAM median optimize (ms) | flatsam median optimize (ms) | ratio flatsam/GTSAM "
              "| flatsam whole process (ms) | error check |")
        print("|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---|")
        for r in results:
            gs, fs = r["gtsam"], r["flatsam"]
            ge, fe = gs.get("final_error"), fs.get("final_error")
            gt, ft = gs.get("median_seconds"), fs.get("median_seconds")
            ratio = f"{ft / gt:.2f}" if gt and ft is not None else "-"
            if r.get("point_edges") and ratio != "-":
                ratio += "*"  # GTSAM time dominated by the Python CustomFactor (see the notes)
            if fe is None:
                check = "FAILED"
            elif ge is None:
                check = "n/a (GTSAM failed)"
            else:
                check = "ok" if fe <= ge * (1 + ERROR_SLACK) else "WORSE"
            print(f"| {r['dataset']} | {size_cells(r)} | {method_label(r)} "
                  f"| {fmt_err(ge) if ge is not None else 'FAILED'} | {gs.get('iterations', '-')} "
                  f"| {fmt_err(fe) if fe is not None else 'FAILED'} | {fs.get('iterations', '-')} "
                  f"| {fmt_ms(gt)} | {fmt_ms(ft)} | {ratio} | {fmt_ms(r['flatsam_process_median_seconds'])} | {check} |")

    notes = []
    for r in results:
        tag = f"{r['dataset']} {r['method']}"
        if r["gtsam_cholesky_error"]:
            notes.append(f"{tag}: GTSAM multifrontal Cholesky raised ({r['gtsam_cholesky_error'][:90]}...); "
                         f"reran with MULTIFRONTAL_QR")
        if r["gtsam_failed"]:
            notes.append(f"{tag}: GTSAM failed: {r['gtsam_failed'][:150]}")
        if r["gtsam"] and not r["gtsam"]["deterministic"]:
            notes.append(f"{tag}: GTSAM error/iterations varied between repeats (first run shown)")
        if r["gtsam"].get("final_error") is not None and r["gtsam"]["final_error"] > r["initial_error"]:
            notes.append(f"{tag}: GTSAM ended above the initial error")
        if args.gtsam_only:
            continue
        if r["flatsam_failed"]:
            notes.append(f"{tag}: flatsam failed: {r['flatsam_failed'][:150]}")
        fs = r["flatsam"]
        if fs and not fs["deterministic"]:
            notes.append(f"{tag}: flatsam error/iterations varied between repeats (first run shown)")
        fi = r["flatsam_reported_initial_error"]
        if fi is not None and not math.isclose(fi, r["initial_error"], rel_tol=1e-6):
            notes.append(f"{tag}: flatsam's initial error {fi:.10g} != GTSAM's {r['initial_error']:.10g}")
        re_ = r["flatsam_final_error_reevaluated_by_gtsam"]
        if fs.get("final_error") is not None and re_ is not None and \
                not math.isclose(re_, fs["final_error"], rel_tol=1e-6):
            notes.append(f"{tag}: flatsam reports {fs['final_error']:.10g}, GTSAM evaluates its written "
                         f"solution at {re_:.10g} (output rounding or a convention difference)")
    print("\nNotes:")
    print(f"- Retraction: flatsam updates poses with the SE(2) exponential map, x <- x * Exp(delta). "
          f"GTSAM {meta['gtsam_version']} here: {conv['gtsam_pose2_retract']} (checked at run time on 1000 random "
          f"poses, max abs diff {conv['max_abs_diff_retract_vs_expmap']:.1e}; vs pose * Pose2(v): "
          f"{conv['max_abs_diff_retract_vs_pose2_of_v']:.2f}). Its between-factor residual is "
          f"{'Logmap(z^-1 * xi^-1 * xj)' if conv['between_residual_is_logmap'] else 'NOT Logmap(z^-1 xi^-1 xj)'}.")
    landmarks = any(r.get("point_edges") for r in results)
    print("- Gauge: GTSAM gets a PriorFactorPose2 (sigma 1e-6) on the first vertex (or the FIX vertices); "
          f"the reported GTSAM error is that of the between{' (and EDGE_SE2_XY)' if landmarks else ''} factors alone.")
    if landmarks:
        print(f"- Landmarks: EDGE_SE2_XY is a gtsam.CustomFactor (this wheel has no PoseToPointFactor2D) with residual "
              f"R^T (l - t) - z and analytic Jacobians for pose * Expmap(v) and l + d (vs Pose2.transformTo: max abs "
              f"diff {conv['pose_point_residual_max_abs_diff_vs_transformTo']:.1e}; Jacobians vs central differences "
              f"through Pose2.retract: {conv['pose_point_jacobians_max_abs_diff_vs_numeric']:.1e}). Keys: pose i is "
              f"symbol('x', i), point j is symbol('l', j). Its error is part of every reported error.")
        print("- *: GTSAM times of landmark rows are not representative of GTSAM itself: the CustomFactor calls back "
              "into Python, and inside GTSAM's optimizers each call gets its own copy of the whole Values, so one "
              "call costs time proportional to the number of variables (dlr: minutes per run). Compare errors there, "
              "not times.")
    print("- GTSAM times are optimizer.optimize() only; the optimizer is constructed beforehand (its constructor "
          "evaluates the initial error). flatsam optimize time is its own solve_seconds; whole process is the "
          "wall time of the `flatsam solve --json` command (load, solve, write).")
    print("- (qr): GTSAM's default multifrontal Cholesky raised IndeterminantLinearSystem, so that row uses "
          "MULTIFRONTAL_QR." + (" --force-qr was given: every GTSAM row uses QR." if args.force_qr else ""))
    for n in notes:
        print(f"- {n}")


if __name__ == "__main__":
    sys.exit(main())
