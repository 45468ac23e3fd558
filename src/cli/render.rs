//! `flatsam render`: a picture of one graph, or of two side by side.

use super::{read, CliError, CliResult};
use flatsam::io::Outputs;
use flatsam::render::{render, ImageFormat, Picture, RenderError, RenderParams};
use std::path::PathBuf;

/// Arguments of `flatsam render`.
#[derive(clap::Args)]
pub struct RenderArgs {
    /// One graph file (g2o or TORO), or two drawn side by side (an initial and a solved graph,
    /// say). A file without vertices is drawn at the initial estimate `solve` starts from.
    #[arg(required = true, num_args = 1..=2)]
    pub inputs: Vec<PathBuf>,
    /// The image: .png or .svg.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Size of each panel in pixels, WIDTHxHEIGHT.
    #[arg(long, default_value = "1000x1000", value_parser = parse_size)]
    pub size: (u32, u32),
    /// Skip lines with unknown tags instead of failing.
    #[arg(long)]
    pub skip_unknown: bool,
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let bad = || format!("expected WIDTHxHEIGHT (e.g. 1000x800), got {s:?}");
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let w: u32 = w.trim().parse().map_err(|_| bad())?;
    let h: u32 = h.trim().parse().map_err(|_| bad())?;
    if w < 16 || h < 16 || w > 16384 || h > 16384 {
        return Err(format!(
            "panel size {w}x{h}: each side must be 16 to 16384 pixels"
        ));
    }
    Ok((w, h))
}

/// Run `flatsam render`.
pub fn run(a: RenderArgs) -> CliResult {
    let format = ImageFormat::of_path(&a.output).ok_or_else(|| {
        CliError::input(format!(
            "{}: the image's extension must be .png or .svg",
            a.output.display()
        ))
    })?;
    let mut outputs = Outputs::new();
    for p in &a.inputs {
        outputs.input(p);
    }
    outputs.output(&a.output)?;
    let mut pictures = Vec::new();
    for p in &a.inputs {
        let doc = read(p, a.skip_unknown)?;
        pictures.push(Picture::of_graph_or_initial(&doc)?);
    }
    let params = RenderParams {
        panel: a.size,
        ..RenderParams::default()
    };
    let image = render(&pictures, &params, format).map_err(|e| match e {
        RenderError::Draw(_) => CliError::from(e),
        _ => CliError::input(e.to_string()),
    })?;
    outputs.stage(&a.output, |w| w.write_all(&image.bytes))?;
    outputs.commit()?;
    let bars: Vec<String> = image.scale_bars.iter().map(|m| format!("{m} m")).collect();
    println!(
        "wrote {} ({}x{} pixels; scale bar {})",
        a.output.display(),
        image.size.0,
        image.size.1,
        bars.join(", ")
    );
    Ok(())
}
