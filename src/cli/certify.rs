//! `flatsam certify`, and the certificate in reports.

use crate::*;

pub(crate) fn certificate_json(c: &Certificate) -> serde_json::Value {
    json!({
        "certified": c.certified,
        "relaxed_cost": c.relaxed_cost,
        "dual_value": c.dual_value,
        "lower_bound": c.lower_bound,
        "duality_gap": c.duality_gap,
        "relative_gap": c.duality_gap / c.relaxed_cost.abs().max(f64::MIN_POSITIVE),
        "min_eigenvalue": c.min_eigenvalue,
        "rank": c.rank,
        "seconds": c.time.as_secs_f64(),
    })
}

pub(crate) fn global_json(g: &GlobalSolution) -> serde_json::Value {
    json!({
        "rank": g.rank,
        "costs": g.costs,
        "iterations": g.iterations,
        "seconds": g.time.as_secs_f64(),
        "verify_seconds": g.verify_time.as_secs_f64(),
        "certificate": certificate_json(&g.certificate),
    })
}

/// The planar pose graph for certification: point landmarks are not part of the relaxation.
pub(crate) fn pose_only_graph(
    doc: &GraphFile,
) -> Result<flatsam_solvers::certify::PlanarPoseGraph, Box<dyn std::error::Error>> {
    if doc.point_edge_count() > 0 {
        return Err(format!(
            "{}: certification covers pose graphs only; this graph has {} pose-point edges",
            doc.name,
            doc.point_edge_count()
        )
        .into());
    }
    Ok(planar_pose_graph(doc)?)
}

pub(crate) fn certify(a: CertifyArgs) -> CliResult {
    let doc = read(&a.input, a.skip_unknown)?;
    let g = pose_only_graph(&doc)?;
    let t0 = Instant::now();
    let candidate = match &a.solution {
        Some(p) => {
            let sol = read(p, a.skip_unknown)?;
            let mut v = flatsam_factors::Values::new();
            for k in g.keys() {
                let pose = sol.poses.get(&k.index()).ok_or_else(|| {
                    format!(
                        "{}: no vertex for pose {} of {}",
                        p.display(),
                        k.index(),
                        a.input.display()
                    )
                })?;
                v.set(*k, *pose);
            }
            v
        }
        None => build_problem(&doc, &ProblemOptions::default())?.values,
    };
    let mut params = CertifyParams::default();
    params.relative_gap_tolerance = a.gap_tol;
    let c = verify(&g, &candidate, &params)?;
    let elapsed = t0.elapsed();
    if a.json {
        let mut j = certificate_json(&c);
        j["input"] = json!(a.input.display().to_string());
        j["solution"] = json!(a.solution.as_ref().map(|p| p.display().to_string()));
        j["poses"] = json!(g.len());
        j["edges"] = json!(g.edges().len());
        j["total_seconds"] = json!(elapsed.as_secs_f64());
        println!("{j}");
        return Ok(());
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
        c.duality_gap,
        c.duality_gap / c.relaxed_cost.abs().max(f64::MIN_POSITIVE)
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
    println!("time           {:.1} ms", elapsed.as_secs_f64() * 1e3);
    Ok(())
}
