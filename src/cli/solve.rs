//! `flatsam solve`: batch, global and online.

use crate::cli::certify::{global_json, pose_only_graph};
use crate::*;

pub(crate) fn solve_online(
    a: &SolveArgs,
    doc: &GraphFile,
    problem: &Problem,
    chart: Chart,
) -> CliResult {
    let mut opts = flatsam::online::OnlineOptions::default();
    opts.window = a.window;
    opts.global_every = a.global_every;
    opts.global_thread = a.global_thread;
    opts.iterations = a.window_iterations;
    opts.optimizer = match a.optimizer {
        OptimizerArg::Lm => flatsam_solvers::WindowOptimizer::LevenbergMarquardt,
        OptimizerArg::Gn => flatsam_solvers::WindowOptimizer::GaussNewton,
        OptimizerArg::Dogleg => return Err("--online takes --optimizer lm or gn".into()),
    };
    opts.chart = chart;
    let run = flatsam::online::replay(doc, problem, &opts)?;
    if let Some(out) = &a.output {
        write_graph(out, doc, &run.estimate)?;
    }
    let r = &run.report;
    if let Some(path) = &a.latencies {
        write_atomically(path, |w| {
            writeln!(w, "# pose\twall_seconds\tcpu_seconds\titerations")?;
            for u in &r.updates {
                let (wall, cpu) = (u.wall.as_secs_f64(), u.cpu.as_secs_f64());
                writeln!(w, "{}\t{wall:.9}\t{cpu:.9}\t{}", u.pose, u.iterations)?;
            }
            Ok(())
        })?;
    }
    if a.json {
        let lat = |l: &flatsam::online::Latency| json!({"count": l.count, "mean": l.mean, "p50": l.p50, "p99": l.p99, "max": l.max, "total": l.total});
        let p = &r.max_prior;
        let t = &r.timings;
        println!(
            "{}",
            json!({
                "input": a.input.display().to_string(), "mode": "online", "window": r.window,
                "poses": r.poses, "edges": r.edges, "latency_seconds": lat(&r.latency),
                "latency_cpu_seconds": lat(&r.latency_cpu),
                "loop_closures_window": r.loop_closures_window, "loop_closures_global": r.loop_closures_global,
                "late_point_edges": r.late_point_edges, "global_solve_seconds": lat(&r.global),
                "global_thread": r.global_thread, "global_apply_seconds": lat(&r.global_apply),
                "final_error": r.final_error, "marginalized": r.marginalized,
                "max_prior": {"variables": p.variables, "dimension": p.dimension, "nonzeros": p.nonzeros, "fill": p.fill, "dense": p.dense},
                "dense_updates": r.dense_updates, "total_seconds": r.total_seconds,
                "slowest_update": r.slowest_update,
                "optimized_updates": r.optimized_updates, "iterations": r.iterations,
                "reused_analyses": r.reused_analyses, "marginalize_seconds": r.marginalize_seconds,
                "stage_seconds": {
                    "setup": t.setup.as_secs_f64(), "linearize": t.linearize.as_secs_f64(),
                    "assemble": t.assemble.as_secs_f64(), "factorize": t.factorize.as_secs_f64(),
                    "solve": t.solve.as_secs_f64(), "evaluate": t.evaluate.as_secs_f64(),
                },
                "output": a.output.as_ref().map(|p| p.display().to_string()),
            })
        );
    } else {
        println!("input       {}", a.input.display());
        for l in r.lines() {
            println!("{l}");
        }
        if let Some(o) = &a.output {
            println!("wrote       {}", o.display());
        }
    }
    Ok(())
}

pub(crate) fn solve(a: SolveArgs) -> CliResult {
    let t0 = Instant::now();
    let doc = read(&a.input, a.skip_unknown)?;
    let mut popts = ProblemOptions::default();
    popts.chart = match a.chart {
        ChartArg::Log => Chart::Log,
        ChartArg::G2o => Chart::G2o,
    };
    popts.init = match a.init {
        InitArg::Auto => Init::Auto,
        InitArg::Vertices => Init::Vertices,
        InitArg::Tree => Init::Tree,
        InitArg::Chordal => Init::Chordal,
        InitArg::Lago => Init::Lago,
    };
    if let Some(r) = a.robust {
        let w = a.robust_width;
        if !(w.is_finite() && w > 0.0) {
            return Err(format!("--robust-width must be positive, got {w}").into());
        }
        popts.robust = Some(match r {
            RobustArg::Huber => RobustKernel::Huber(w),
            RobustArg::Cauchy => RobustKernel::Cauchy(w),
            RobustArg::Tukey => RobustKernel::Tukey(w),
            RobustArg::GemanMcclure => RobustKernel::GemanMcClure(w),
            RobustArg::Dcs => RobustKernel::Dcs(w),
        });
    }
    let problem = build_problem(&doc, &popts)?;
    let load = t0.elapsed();
    if a.online {
        return solve_online(&a, &doc, &problem, popts.chart);
    }
    let method = match a.optimizer {
        OptimizerArg::Lm => Method::LevenbergMarquardt,
        OptimizerArg::Gn => Method::GaussNewton,
        OptimizerArg::Dogleg => Method::Dogleg,
    };
    let mut params = NonlinearParams::default();
    params.max_iterations = a.max_iterations;
    params.relative_tolerance = a.rel_tol;
    params.absolute_tolerance = a.abs_tol;
    if !a.quiet && !a.json {
        for n in &problem.notes {
            eprintln!("note: {n}");
        }
    }
    let t1 = Instant::now();
    let mut problem = problem;
    let global = if a.global {
        let g = pose_only_graph(&doc)?;
        // the staircase starts from the chordal initialisation unless told otherwise
        let start = match a.init {
            InitArg::Auto => chordal_initialization(&g, &first_pose(&doc, &g))?,
            _ => problem.values.clone(),
        };
        let sol = solve_global(&g, &start, &GlobalParams::default())?;
        for (k, p) in sol.poses.iter_typed::<Pose2>() {
            problem.values.set(k, *p);
        }
        if !a.quiet && !a.json {
            eprintln!(
                "global: rank {}, relaxed cost {:.10e}, {} (gap {:.3e}), {:.1} ms (verification {:.1} ms)",
                sol.rank,
                sol.certificate.relaxed_cost,
                if sol.certificate.certified { "certified" } else { "not certified" },
                sol.certificate.duality_gap,
                sol.time.as_secs_f64() * 1e3,
                sol.verify_time.as_secs_f64() * 1e3
            );
        }
        Some(sol)
    } else {
        None
    };
    let quiet = a.quiet;
    let (values, report) = optimize(&problem, method, params, |r| {
        if !quiet {
            eprintln!(
                "iteration {:3}  error {:.10e}  {} {:.3e}  steps {}",
                r.iteration,
                r.error,
                match method {
                    Method::LevenbergMarquardt => "lambda",
                    Method::Dogleg => "radius",
                    Method::GaussNewton => "-",
                },
                r.parameter,
                r.inner_steps
            );
        }
    })?;
    let solve_time = t1.elapsed();
    let t2 = Instant::now();
    if let Some(out) = &a.output {
        write_graph(out, &doc, &values)?;
    }
    let write_time = t2.elapsed();
    let chart = match a.chart {
        ChartArg::Log => "log",
        ChartArg::G2o => "g2o",
    };
    if a.json {
        let t = &report.timings;
        let out = json!({
            "input": a.input.display().to_string(),
            "poses": doc.pose_ids().len(),
            "points": doc.point_ids().len(),
            "edges": doc.edges.len(),
            "pose_edges": doc.pose_edge_count(),
            "point_edges": doc.point_edge_count(),
            "skipped": doc.skipped,
            "components": problem.components.len(),
            "init": problem.init.as_str(),
            "fixed": problem.fixed.iter().map(|k| k.to_string()).collect::<Vec<_>>(),
            "notes": problem.notes,
            "optimizer": method.as_str(),
            "chart": chart,
            "initial_error": report.initial_error,
            "initial_chi2": 2.0 * report.initial_error,
            "final_error": report.final_error,
            "final_chi2": 2.0 * report.final_error,
            "iterations": report.iterations,
            "errors": report.errors,
            "stop_reason": report.stop_reason.as_str(),
            "converged": report.stop_reason.converged(),
            "rank_deficient": report.rank_deficient,
            "unconstrained": report.unconstrained.iter().map(|k| k.to_string()).collect::<Vec<_>>(),
            "variables": report.variables,
            "dimension": report.dimension,
            "hessian_nnz": report.hessian_nnz,
            "factor_nnz": report.factor_nnz,
            "load_seconds": secs(load),
            "solve_seconds": secs(solve_time),
            "write_seconds": secs(write_time),
            "timings": {
                "setup": secs(t.setup),
                "linearize": secs(t.linearize),
                "assemble": secs(t.assemble),
                "factorize": secs(t.factorize),
                "solve": secs(t.solve),
                "evaluate": secs(t.evaluate),
            },
            "output": a.output.as_ref().map(|p| p.display().to_string()),
            "global": global.as_ref().map(global_json),
        });
        println!("{out}");
    } else {
        print_report(
            &a, &doc, &problem, method, chart, &report, load, solve_time, write_time,
        );
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn print_report(
    a: &SolveArgs,
    doc: &GraphFile,
    problem: &Problem,
    method: Method,
    chart: &str,
    r: &SolveReport,
    load: std::time::Duration,
    solve: std::time::Duration,
    write: std::time::Duration,
) {
    println!("input       {}", a.input.display());
    println!(
        "graph       {} poses, {} points, {} edges ({} pose-pose, {} pose-point), {} component(s)",
        doc.pose_ids().len(),
        doc.point_ids().len(),
        doc.edges.len(),
        doc.pose_edge_count(),
        doc.point_edge_count(),
        problem.components.len()
    );
    for (tag, n) in &doc.skipped {
        println!("skipped     {n} line(s) tagged {tag}");
    }
    println!("init        {}", problem.init.as_str());
    let fixed: Vec<String> = problem.fixed.iter().map(|k| k.to_string()).collect();
    println!("fixed       {}", fixed.join(" "));
    println!("optimizer   {} (chart {chart})", method.as_str());
    println!(
        "initial     error {:.10e}   chi2 {:.10e}",
        r.initial_error,
        2.0 * r.initial_error
    );
    println!(
        "final       error {:.10e}   chi2 {:.10e}",
        r.final_error,
        2.0 * r.final_error
    );
    println!("iterations  {} (stop: {})", r.iterations, r.stop_reason);
    if r.rank_deficient || !r.unconstrained.is_empty() {
        let u: Vec<String> = r.unconstrained.iter().map(|k| k.to_string()).collect();
        println!(
            "warning     the system is rank deficient; unconstrained variables: {}",
            if u.is_empty() {
                "(a direction spanning several variables)".to_string()
            } else {
                u.join(" ")
            }
        );
    }
    let t = &r.timings;
    println!(
        "time        load {:.1} ms, solve {:.1} ms (setup {:.1}, linearize {:.1}, assemble {:.1}, factorize {:.1}, solve {:.1}, evaluate {:.1}), write {:.1} ms",
        load.as_secs_f64() * 1e3,
        solve.as_secs_f64() * 1e3,
        t.setup.as_secs_f64() * 1e3,
        t.linearize.as_secs_f64() * 1e3,
        t.assemble.as_secs_f64() * 1e3,
        t.factorize.as_secs_f64() * 1e3,
        t.solve.as_secs_f64() * 1e3,
        t.evaluate.as_secs_f64() * 1e3,
        write.as_secs_f64() * 1e3
    );
    if let Some(o) = &a.output {
        println!("wrote       {}", o.display());
    }
}
