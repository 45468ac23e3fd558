//! `flatsam eval`: the relations metric of Kümmerle et al. on a time-stamped trajectory.

use crate::*;
use flatsam::eval::{
    evaluate, parse_stamps, read_relations, read_trajectory, trajectory_from_graph, ErrorStats,
    Trajectory,
};

/// Exit code for input that cannot be read or evaluated.
const BAD_INPUT: u8 = 2;

pub(crate) fn eval(a: EvalArgs) -> ExitCode {
    match run(&a) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(BAD_INPUT)
        }
    }
}

fn is_g2o(p: &Path) -> bool {
    p.extension().is_some_and(|e| e.eq_ignore_ascii_case("g2o"))
}

fn load_trajectory(a: &EvalArgs) -> CliResult<Trajectory> {
    if !is_g2o(&a.trajectory) {
        if let Some(s) = &a.stamps {
            return Err(format!(
                "--stamps {} applies to .g2o trajectories only; {} is read as `t x y theta` text",
                s.display(),
                a.trajectory.display()
            )
            .into());
        }
        return Ok(read_trajectory(&a.trajectory)?);
    }
    let stamps = match &a.stamps {
        Some(s) => s.clone(),
        None => {
            let s = a.trajectory.with_extension("stamps");
            if !s.exists() {
                return Err(format!(
                    "a .g2o trajectory needs vertex stamps: pass --stamps FILE (`<vertex id> <timestamp>` per line); {} does not exist",
                    s.display()
                )
                .into());
            }
            s
        }
    };
    let doc = read(&a.trajectory, true)?;
    let text = std::fs::read_to_string(&stamps).map_err(|source| flatsam::io::IoError::Io {
        path: stamps.clone(),
        source,
    })?;
    let name = stamps.display().to_string();
    let table = parse_stamps(&text, &name)?;
    Ok(trajectory_from_graph(&doc, &table, &name)?)
}

type CliResult<T> = Result<T, Box<dyn std::error::Error>>;

fn stats_json(s: &ErrorStats) -> serde_json::Value {
    json!({"mean": s.mean, "std": s.std, "max": s.max, "mean_squared": s.mean_squared})
}

fn run(a: &EvalArgs) -> CliResult<()> {
    let trajectory = load_trajectory(a)?;
    let relations = read_relations(&a.relations)?;
    let r = evaluate(&trajectory, &relations);
    if r.used == 0 {
        return Err(format!(
            "none of the {} relations falls inside the trajectory's time span ({} poses)",
            relations.len(),
            trajectory.len()
        )
        .into());
    }
    if a.json {
        println!(
            "{}",
            json!({
                "trajectory": a.trajectory.display().to_string(),
                "relations_file": a.relations.display().to_string(),
                "poses": trajectory.len(),
                "relations": relations.len(),
                "used": r.used,
                "exact": r.exact,
                "interpolated": r.interpolated,
                "skipped": r.skipped,
                "translation_m": stats_json(&r.translation),
                "rotation_deg": stats_json(&r.rotation_deg),
            })
        );
        return Ok(());
    }
    let (t, q) = (&r.translation, &r.rotation_deg);
    println!(
        "trajectory   {} ({} poses)",
        a.trajectory.display(),
        trajectory.len()
    );
    println!(
        "relations    {} ({})",
        relations.len(),
        a.relations.display()
    );
    println!(
        "used         {} ({} exact, {} interpolated), {} skipped (outside the trajectory)",
        r.used, r.exact, r.interpolated, r.skipped
    );
    println!(
        "translation  mean {:.4} m, std {:.4} m, max {:.4} m, mean square {:.5} m²",
        t.mean, t.std, t.max, t.mean_squared
    );
    println!(
        "rotation     mean {:.4} deg, std {:.4} deg, max {:.4} deg, mean square {:.4} deg²",
        q.mean, q.std, q.max, q.mean_squared
    );
    Ok(())
}
