//! What `flatsam solve` reports: the report's structure (printed as text or as JSON with
//! `--json`), each iteration's line, the global solve's summary and the robust verdicts.

use super::super::ms;
use flatsam::io::GraphFile;
use flatsam::problem::Problem;
use flatsam::robust::{RobustOn, Verdict};
use flatsam::solve::{DcsScale, GncSummary, Method};
use flatsam_solvers::certify::GlobalSolution;
use flatsam_solvers::{IterationRecord, SolveReport};
use std::io::Write;
use std::time::Duration;

/// What `solve --json` prints.
#[derive(serde::Serialize)]
pub(super) struct Report<'a> {
    pub(super) input: String,
    pub(super) poses: usize,
    pub(super) points: usize,
    pub(super) edges: usize,
    pub(super) lines: usize,
    pub(super) pose_edges: usize,
    pub(super) point_edges: usize,
    pub(super) line_edges: usize,
    pub(super) skipped: &'a std::collections::BTreeMap<String, usize>,
    pub(super) components: usize,
    pub(super) init: &'static str,
    pub(super) fixed: Vec<String>,
    pub(super) notes: &'a [String],
    pub(super) optimizer: &'static str,
    pub(super) chart: &'static str,
    pub(super) initial_chi2: f64,
    pub(super) final_chi2: f64,
    pub(super) converged: bool,
    #[serde(flatten)]
    pub(super) solve: &'a SolveReport,
    #[serde(serialize_with = "crate::cli::seconds")]
    pub(super) load_seconds: Duration,
    #[serde(serialize_with = "crate::cli::seconds")]
    pub(super) solve_seconds: Duration,
    #[serde(serialize_with = "crate::cli::seconds")]
    pub(super) write_seconds: Duration,
    pub(super) output: Option<String>,
    pub(super) global: Option<&'a GlobalSolution>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(super) robust: Option<RobustReport<'a>>,
}

/// The robust part of `solve --json`.
#[derive(serde::Serialize)]
pub(super) struct RobustReport<'a> {
    pub(super) method: &'static str,
    pub(super) on: &'static str,
    pub(super) width: f64,
    pub(super) doubted: usize,
    pub(super) outliers: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(super) gnc: Option<GncSummary>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(super) dcs_scale: Option<DcsScale>,
    /// Every doubted edge with its verdict.
    pub(super) edges: &'a [Verdict],
}

/// The robust method's part of the report, with every doubted edge's verdict.
pub(super) fn robust_report<'a>(
    problem: &Problem,
    verdicts: Option<&'a [Verdict]>,
    gnc: Option<GncSummary>,
    dcs_scale: Option<DcsScale>,
) -> Option<RobustReport<'a>> {
    problem
        .robust
        .as_ref()
        .zip(verdicts)
        .map(|(r, v)| RobustReport {
            method: r.method.as_str(),
            on: match r.on {
                RobustOn::Loops => "loops",
                RobustOn::All => "all",
            },
            width: r.width(),
            doubted: v.len(),
            outliers: v.iter().filter(|v| v.outlier).count(),
            gnc,
            dcs_scale,
            edges: v,
        })
}

pub(super) fn print_iteration(method: Method, r: &IterationRecord) {
    eprintln!(
        "iteration {:3}  error {:.10e}  {} {:.3e}  steps {}",
        r.iteration,
        r.error,
        match method {
            Method::LevenbergMarquardt | Method::Auto => "lambda",
            Method::Dogleg => "radius",
            Method::GaussNewton => "-",
        },
        r.parameter,
        r.inner_steps
    );
}

pub(super) fn print_global(sol: &GlobalSolution) {
    eprintln!(
        "global: rank {}, relaxed cost {:.10e}, {} (gap {:.3e}), {:.1} ms (verification {:.1} ms)",
        sol.rank,
        sol.certificate.relaxed_cost,
        if sol.certificate.certified {
            "certified"
        } else {
            "not certified"
        },
        sol.certificate.duality_gap,
        ms(sol.time),
        ms(sol.verify_time)
    );
}

pub(super) fn print_report(
    w: &mut dyn Write,
    r: &Report,
    doc: &GraphFile,
    problem: &Problem,
) -> std::io::Result<()> {
    writeln!(w, "input       {}", r.input)?;
    writeln!(
        w,
        "graph       {} poses, {} points, {} lines, {} edges ({} pose-pose, {} pose-point, {} pose-line), {} component(s)",
        r.poses, r.points, r.lines, r.edges, r.pose_edges, r.point_edges, r.line_edges, r.components
    )?;
    for (tag, n) in &doc.skipped {
        writeln!(w, "skipped     {n} line(s) tagged {tag}")?;
    }
    writeln!(w, "init        {}", problem.init.as_str())?;
    writeln!(w, "fixed       {}", crate::cli::abbreviated(&r.fixed, 12))?;
    writeln!(w, "optimizer   {} (chart {})", r.optimizer, r.chart)?;
    let s = r.solve;
    writeln!(
        w,
        "initial     error {:.10e}   chi2 {:.10e}",
        s.initial_error, r.initial_chi2
    )?;
    writeln!(
        w,
        "final       error {:.10e}   chi2 {:.10e}",
        s.final_error, r.final_chi2
    )?;
    writeln!(w, "iterations  {} (stop: {})", s.iterations, s.stop_reason)?;
    if s.rank_deficient || !s.unconstrained.is_empty() {
        let u: Vec<String> = s.unconstrained.iter().map(|k| k.to_string()).collect();
        writeln!(
            w,
            "warning     the system is rank deficient; unconstrained variables: {}",
            if u.is_empty() {
                "(a direction spanning several variables)".to_string()
            } else {
                u.join(" ")
            }
        )?;
    }
    if let Some(it) = &s.iterative {
        writeln!(
            w,
            "linear      multigrid-preconditioned CG: {} solves, {} iterations (at most {}), {} hierarchies of levels {:?}{}",
            it.solves,
            it.iterations,
            it.max_iterations,
            it.hierarchies,
            it.levels,
            if it.unconverged > 0 {
                format!(", {} unconverged", it.unconverged)
            } else {
                String::new()
            }
        )?;
    }
    let t = &s.timings;
    writeln!(
        w,
        "time        load {:.1} ms, solve {:.1} ms (setup {:.1}, linearize {:.1}, assemble {:.1}, factorize {:.1}, solve {:.1}, evaluate {:.1}), write {:.1} ms",
        ms(r.load_seconds),
        ms(r.solve_seconds),
        ms(t.setup),
        ms(t.linearize),
        ms(t.assemble),
        ms(t.factorize),
        ms(t.solve),
        ms(t.evaluate),
        ms(r.write_seconds)
    )?;
    if let Some(rr) = &r.robust {
        print_robust(w, rr)?;
    }
    if let Some(o) = &r.output {
        writeln!(w, "wrote       {o}")?;
    }
    Ok(())
}

fn print_robust(w: &mut dyn Write, r: &RobustReport) -> std::io::Result<()> {
    write!(
        w,
        "robust      {} on {} (width {}): {} doubted edges, {} judged outliers",
        r.method, r.on, r.width, r.doubted, r.outliers
    )?;
    match &r.gnc {
        Some(g) => writeln!(
            w,
            "; {} GNC steps, {} iterations ({})",
            g.steps,
            g.inner_iterations,
            g.stop.as_str()
        )?,
        None => match &r.dcs_scale {
            Some(d) => writeln!(
                w,
                "; chi2/dof {:.3} at Phi = 1: Phi = {:.3}, from the {} start",
                d.chi2_per_dof,
                d.phi,
                d.start.as_str()
            )?,
            None => writeln!(w)?,
        },
    }
    for v in r.edges.iter().filter(|v| v.outlier) {
        write!(w, "{}", outlier_line(v))?;
        match v.switch {
            Some(s) => writeln!(w, "  switch {s:.4}")?,
            None => writeln!(w)?,
        }
    }
    Ok(())
}

/// The report line of an edge judged an outlier (without its switch), shared with `online`.
pub(in crate::cli) fn outlier_line(v: &Verdict) -> String {
    format!(
        "outlier     line {}: {} -> {}  chi2 {:.4e}  weight {:.3e}",
        v.line, v.from, v.to, v.chi2, v.weight
    )
}
