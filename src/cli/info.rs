//! `flatsam info` and `flatsam convert`.

use crate::*;

pub(crate) fn info(a: InfoArgs) -> CliResult {
    let doc = read(&a.input, a.skip_unknown)?;
    let problem = build_problem(&doc, &ProblemOptions::default())?;
    let mut backward = 0;
    let mut pairs: BTreeMap<(u64, u64, bool), usize> = BTreeMap::new();
    let mut ill = Vec::new();
    for e in &doc.edges {
        if e.from > e.to {
            backward += 1;
        }
        let is_pose = matches!(e.kind, EdgeKind::Pose { .. });
        *pairs
            .entry((e.from.min(e.to), e.from.max(e.to), is_pose))
            .or_default() += 1;
        let cond = match &e.kind {
            EdgeKind::Pose { information, .. } => condition(information),
            EdgeKind::Point { information, .. } => {
                let ev = information.symmetric_eigenvalues();
                ev.max() / ev.min()
            }
        };
        if cond > 1e6 {
            ill.push((e.line, cond));
        }
    }
    let duplicates: usize = pairs.values().filter(|&&n| n > 1).map(|n| n - 1).sum();
    let worst = ill
        .iter()
        .cloned()
        .fold(None, |acc: Option<(usize, f64)>, x| match acc {
            Some(a) if a.1 >= x.1 => Some(a),
            _ => Some(x),
        });
    if a.json {
        println!(
            "{}",
            json!({
                "input": a.input.display().to_string(),
                "pose_vertices": doc.poses.len(),
                "point_vertices": doc.points.len(),
                "poses": doc.pose_ids().len(),
                "points": doc.point_ids().len(),
                "pose_edges": doc.pose_edge_count(),
                "point_edges": doc.point_edge_count(),
                "fixed": doc.fixed,
                "skipped": doc.skipped,
                "components": problem.components.iter().map(|c| json!({"poses": c.poses, "points": c.points, "anchors": c.anchors})).collect::<Vec<_>>(),
                "backward_edges": backward,
                "duplicate_edges": duplicates,
                "ill_conditioned": ill.len(),
                "worst_condition": worst.map(|w| json!({"line": w.0, "condition": w.1})),
            })
        );
        return Ok(());
    }
    println!("input            {}", a.input.display());
    println!(
        "vertices         {} VERTEX_SE2, {} VERTEX_XY",
        doc.poses.len(),
        doc.points.len()
    );
    println!(
        "poses / points   {} / {}",
        doc.pose_ids().len(),
        doc.point_ids().len()
    );
    println!(
        "edges            {} EDGE_SE2, {} EDGE_SE2_XY",
        doc.pose_edge_count(),
        doc.point_edge_count()
    );
    if !doc.fixed.is_empty() {
        println!("fixed            {:?}", doc.fixed);
    }
    for (tag, n) in &doc.skipped {
        println!("skipped          {n} line(s) tagged {tag}");
    }
    println!("components       {}", problem.components.len());
    for (i, c) in problem.components.iter().enumerate().take(10) {
        println!("  {}: {} poses, {} points", i + 1, c.poses, c.points);
    }
    println!("backward edges   {backward} (from > to)");
    println!("duplicate edges  {duplicates}");
    match worst {
        Some((line, c)) => println!(
            "ill-conditioned  {} information matrices with condition > 1e6 (worst {:.3e} at line {line})",
            ill.len(),
            c
        ),
        None => println!("ill-conditioned  0 information matrices with condition > 1e6"),
    }
    Ok(())
}

fn condition(m: &Matrix3<f64>) -> f64 {
    let ev = m.symmetric_eigenvalues();
    ev.max() / ev.min()
}

pub(crate) fn convert(a: ConvertArgs) -> CliResult {
    let doc = read(&a.input, a.skip_unknown)?;
    let problem = build_problem(&doc, &ProblemOptions::default())?;
    write_graph(&a.output, &doc, &problem.values)?;
    eprintln!(
        "wrote {} ({} poses, {} edges)",
        a.output.display(),
        doc.pose_ids().len(),
        doc.edges.len()
    );
    Ok(())
}
