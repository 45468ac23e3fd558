//! `flatsam certify`: is a pose-graph solution the relaxation's global optimum?

use super::{ms, print_json, read, CliError, CliResult};
use flatsam::problem::{build_problem, pose_graph_only, ProblemOptions};
use flatsam_solvers::certify::{verify, Certificate, CertifyParams};
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `flatsam certify`.
#[derive(clap::Args)]
pub struct CertifyArgs {
    /// The pose graph.
    pub input: PathBuf,
    /// A solution to verify (a g2o file with the vertices); default: the input's own vertices.
    pub solution: Option<PathBuf>,
    /// Certified when the duality gap is at most this fraction of the relaxed cost.
    #[arg(long, default_value_t = 1e-6)]
    pub gap_tol: f64,
    /// Skip lines with unknown tags instead of failing.
    #[arg(long)]
    pub skip_unknown: bool,
    /// Print the report as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// No progress on stderr.
    #[arg(short, long)]
    pub quiet: bool,
}

/// What `certify --json` prints.
#[derive(serde::Serialize)]
struct Report<'a> {
    #[serde(flatten)]
    certificate: &'a Certificate,
    input: String,
    solution: Option<String>,
    poses: usize,
    edges: usize,
    total_seconds: f64,
}

/// Run `flatsam certify`.
pub fn run(a: CertifyArgs) -> CliResult {
    let doc = read(&a.input, a.skip_unknown)?;
    let g = pose_graph_only(&doc)?;
    let t0 = Instant::now();
    let candidate = match &a.solution {
        Some(p) => {
            let sol = read(p, a.skip_unknown)?;
            let mut v = flatsam_factors::Values::new();
            for k in g.keys() {
                let pose = sol.poses.get(&k.index()).ok_or_else(|| {
                    CliError::input(format!(
                        "{}: no vertex for pose {} of {}",
                        p.display(),
                        k.index(),
                        a.input.display()
                    ))
                })?;
                v.set(*k, *pose);
            }
            v
        }
        None => build_problem(&doc, &ProblemOptions::default())?.values,
    };
    let mut params = CertifyParams::default();
    params.relative_gap_tolerance = a.gap_tol;
    let bar = super::progress_bar(a.quiet, "{spinner} certifying {msg} ({elapsed})");
    if let Some(b) = &bar {
        b.set_message(format!("{} poses", g.len()));
    }
    let c = verify(&g, &candidate, &params)?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let elapsed = t0.elapsed();
    if a.json {
        return print_json(&Report {
            certificate: &c,
            input: a.input.display().to_string(),
            solution: a.solution.as_ref().map(|p| p.display().to_string()),
            poses: g.len(),
            edges: g.edges().len(),
            total_seconds: elapsed.as_secs_f64(),
        });
    }
    println!(
        "input          {} ({} poses, {} edges)",
        a.input.display(),
        g.len(),
        g.edges().len()
    );
    if let Some(p) = &a.solution {
        println!("solution       {}", p.display());
    }
    println!(
        "relaxed cost   {:.10e} (translations optimal for the candidate's rotations)",
        c.relaxed_cost
    );
    println!("lower bound    {:.10e}", c.lower_bound);
    println!(
        "duality gap    {:.3e} (relative {:.3e})",
        c.duality_gap, c.relative_gap
    );
    println!(
        "min eigenvalue {:.3e} of the certificate matrix",
        c.min_eigenvalue
    );
    if c.certified {
        println!("result         certified: globally optimal for the relaxed cost");
    } else {
        println!("result         not certified");
        if let Some(ev) = &c.eigenvector {
            let mut idx: Vec<usize> = (0..ev.len()).collect();
            idx.sort_by(|&i, &j| ev[j].norm().total_cmp(&ev[i].norm()));
            let top: Vec<String> = idx
                .iter()
                .take(5)
                .map(|&i| format!("{} ({:.2})", g.keys()[i], ev[i].norm()))
                .collect();
            println!(
                "               the negative-curvature direction moves mostly {}",
                top.join(", ")
            );
        }
    }
    println!("time           {:.1} ms", ms(elapsed));
    Ok(())
}
