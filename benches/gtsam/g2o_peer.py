"""g2o's Gauss-Newton on a pose graph, through the g2opy wheel.

g2o is run as its own tool runs it: the graph loaded from a .g2o file (the file's vertices,
or the odometry chain for files without any, as GTSAM starts), the gauge fixed with
find_gauge(), SE(2) block solver over Eigen's sparse Cholesky (the linear solver g2o builds
without CHOLMOD or CSparse).

g2o's optimize(k) runs exactly k iterations, uphill ones included, and has no stopping rule.
Its time is measured as optimize(k*) on a freshly loaded optimizer, with k* learnt
beforehand (untimed) as the first iteration whose chi2 (g2o's own) is within 1e-6 of the
lowest of 100 iterations: the time to its best, known with hindsight, which spares g2o
any test between iterations. Its final error is reported in GTSAM's measure
(compare.reevaluate on the saved solution), so that the three sides compare on one cost.
g2o's EDGE_SE2 error is (R_i^T (t_j - t_i) - t~, theta_j - theta_i - theta~), not the
SE(2) logarithm GTSAM and flatsam use, so its optimum sits slightly off theirs.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import compare as c

try:
    import g2opy as g2o
except ImportError:  # the column is left out when the wheel is missing
    g2o = None

REL_DECREASE = 1e-6
MAX_ITERATIONS = 100


def available() -> bool:
    return g2o is not None


def write_input(g: c.PoseGraph, vertices: dict, path: Path) -> None:
    """The pose graph with `vertices` as VERTEX_SE2 lines, every edge as it was read."""
    with open(path, "w", encoding="ascii") as fh:
        for vid, (x, y, th) in sorted(vertices.items()):
            fh.write(f"VERTEX_SE2 {vid} {float(x)!r} {float(y)!r} {float(th)!r}\n")
        for e in g.edges:
            info = [e.info[r, k] for r, k in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))]
            numbers = " ".join(repr(float(v)) for v in (*e.meas, *info))
            fh.write(f"EDGE_SE2 {e.i} {e.j} {numbers}\n")


class G2oRunner:
    """Repeated, timed Gauss-Newton runs on one input file. (Levenberg-Marquardt is left out:
    its damping restarts at every optimize() call, so the iterations cannot be learnt one
    call at a time, and it has no stopping rule of its own but a failed step.)"""

    def __init__(self, p: c.Problem, g: c.PoseGraph, vertices: dict):
        self.p = p
        self.dir = tempfile.TemporaryDirectory(prefix="flatsam-g2o-")
        self.input = Path(self.dir.name) / "input.g2o"
        write_input(g, vertices, self.input)
        self.iterations = self._learn_iterations()

    def _optimizer(self):
        opt = g2o.SparseOptimizer()
        solver = g2o.BlockSolverSE2(g2o.LinearSolverEigenSE2())
        opt.set_algorithm(g2o.OptimizationAlgorithmGaussNewton(solver))
        if not opt.load(str(self.input)):
            raise RuntimeError(f"g2o could not load {self.input}")
        gauge = opt.find_gauge()
        if gauge is not None and opt.gauge_freedom():
            gauge.set_fixed(True)
        opt.initialize_optimization()
        return opt

    def _learn_iterations(self) -> int:
        opt = self._optimizer()
        chi2 = []
        for _ in range(MAX_ITERATIONS):
            opt.optimize(1)
            opt.compute_active_errors()
            chi2.append(opt.chi2())
        best = min(chi2)
        return next(k for k, x in enumerate(chi2, 1) if x <= best * (1 + REL_DECREASE))

    def run(self) -> dict:
        opt = self._optimizer()
        t0 = time.perf_counter()
        opt.optimize(self.iterations)
        seconds = time.perf_counter() - t0
        out = Path(self.dir.name) / "solved.g2o"
        opt.save(str(out))
        return {"optimize_seconds": seconds, "iterations": self.iterations,
                "final_error": c.reevaluate(self.p, out)}
