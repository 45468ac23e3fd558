//! Pictures of graphs and maps, without a viewer: PNG or SVG through `plotters`.
//!
//! A [`Picture`] is what is drawn in one panel: poses (and the trajectory through them in id
//! order), edges by class — sequential (odometry and scan matches between consecutive poses),
//! loop closures (every other pose-pose edge) and landmark observations — point landmarks, and
//! optionally an occupancy grid underneath. [`render`] lays one or more pictures side by side
//! (an initial and a solved graph, say), each fitted to its own panel with the world's aspect
//! ratio kept (one metre is as long across as up), north up, and a scale bar of a round length
//! ([`scale_bar`]) in its lower-left corner.
//!
//! The world-to-pixel map of a panel of `w × h` pixels, for a bounding box `[x₀, x₁] × [y₀, y₁]`
//! grown by a margin, is `u = u₀ + s (x − x₀)`, `v = v₀ + s (y₁ − y)` with the one scale
//! `s = min(w / (x₁ − x₀), h / (y₁ − y₀))` and `(u₀, v₀)` centring the box.

mod picture;

pub use picture::{EdgeClass, Picture};

use crate::map::OccupancyGrid;
use plotters::prelude::*;
use std::path::Path;

/// Image format, from the output's extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageFormat {
    /// 8-bit RGB PNG.
    Png,
    /// SVG text.
    Svg,
}

impl ImageFormat {
    /// The format a path's extension names (`.png`, `.svg`, any case), if any.
    pub fn of_path(path: &Path) -> Option<ImageFormat> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "png" => Some(ImageFormat::Png),
            "svg" => Some(ImageFormat::Svg),
            _ => None,
        }
    }
}

/// How pictures are drawn.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderParams {
    /// Size of one panel (pixels).
    pub panel: (u32, u32),
    /// Free border around the drawing, as a fraction of the panel's smaller side.
    pub margin: f64,
    /// Poses are drawn as dots when there are at most this many, else as the trajectory only.
    pub max_pose_dots: usize,
    /// Radius of a pose's dot (pixels).
    pub pose_radius: u32,
}

impl Default for RenderParams {
    fn default() -> Self {
        RenderParams {
            panel: (1000, 1000),
            margin: 0.04,
            max_pose_dots: 3000,
            pose_radius: 2,
        }
    }
}

/// Why a picture could not be made.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// Nothing to draw (no finite pose, point or grid).
    #[error("nothing to draw: no pose, point or grid")]
    Empty,
    /// The panel size is zero or the image too large.
    #[error("image size {0}×{1} is out of range")]
    Size(u32, u32),
    /// The drawing backend failed.
    #[error("drawing failed: {0}")]
    Draw(String),
}

fn draw_err<E: std::fmt::Debug>(e: E) -> RenderError {
    RenderError::Draw(format!("{e:?}"))
}

/// A rendered image.
#[derive(Clone, Debug)]
pub struct Rendered {
    /// The image file's bytes.
    pub bytes: Vec<u8>,
    /// Each panel's scale bar (metres).
    pub scale_bars: Vec<f64>,
    /// The image's size (pixels).
    pub size: (u32, u32),
}

/// The pictures side by side, one panel each, as an image file's bytes.
pub fn render(
    pictures: &[Picture<'_>],
    params: &RenderParams,
    format: ImageFormat,
) -> Result<Rendered, RenderError> {
    let (pw, ph) = params.panel;
    let n = pictures.len().max(1) as u32;
    let width = pw.checked_mul(n).filter(|w| *w > 0 && *w <= 1 << 15);
    let Some(width) = width.filter(|_| ph > 0 && ph <= 1 << 15) else {
        return Err(RenderError::Size(pw.saturating_mul(n), ph));
    };
    if pictures.is_empty() || pictures.iter().any(|p| p.bounds().is_none()) {
        return Err(RenderError::Empty);
    }
    match format {
        ImageFormat::Png => {
            let mut rgb = vec![0u8; width as usize * ph as usize * 3];
            let root = BitMapBackend::with_buffer(&mut rgb, (width, ph)).into_drawing_area();
            let scale_bars = draw_panels(root, pictures, params, true)?;
            let bytes = encode_png(&rgb, width, ph)?;
            Ok(Rendered {
                bytes,
                scale_bars,
                size: (width, ph),
            })
        }
        ImageFormat::Svg => {
            let mut text = String::new();
            let root = SVGBackend::with_string(&mut text, (width, ph)).into_drawing_area();
            let scale_bars = draw_panels(root, pictures, params, false)?;
            Ok(Rendered {
                bytes: text.into_bytes(),
                scale_bars,
                size: (width, ph),
            })
        }
    }
}

fn encode_png(rgb: &[u8], width: u32, height: u32) -> Result<Vec<u8>, RenderError> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, width, height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header().map_err(draw_err)?;
    w.write_image_data(rgb).map_err(draw_err)?;
    w.finish().map_err(draw_err)?;
    Ok(out)
}

fn draw_panels<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    pictures: &[Picture<'_>],
    params: &RenderParams,
    raster: bool,
) -> Result<Vec<f64>, RenderError> {
    root.fill(&WHITE).map_err(draw_err)?;
    let panels = root.split_evenly((1, pictures.len()));
    let mut bars = Vec::with_capacity(pictures.len());
    for (area, picture) in panels.iter().zip(pictures) {
        bars.push(draw_picture(area, picture, params, raster)?);
    }
    root.present().map_err(draw_err)?;
    Ok(bars)
}

/// World to pixel, for one panel.
#[derive(Clone, Copy, Debug)]
struct View {
    x0: f64,
    y1: f64,
    scale: f64,
    u0: f64,
    v0: f64,
}

impl View {
    fn fit(bounds: (f64, f64, f64, f64), size: (u32, u32), margin: f64) -> View {
        let (x0, y0, x1, y1) = bounds;
        let (w, h) = (size.0 as f64, size.1 as f64);
        let pad = margin * w.min(h);
        let (iw, ih) = ((w - 2.0 * pad).max(1.0), (h - 2.0 * pad).max(1.0));
        let (dx, dy) = ((x1 - x0).max(1e-9), (y1 - y0).max(1e-9));
        let scale = (iw / dx).min(ih / dy);
        View {
            x0,
            y1,
            scale,
            u0: pad + 0.5 * (iw - scale * dx),
            v0: pad + 0.5 * (ih - scale * dy),
        }
    }
    fn px(&self, x: f64, y: f64) -> (i32, i32) {
        let u = self.u0 + self.scale * (x - self.x0);
        let v = self.v0 + self.scale * (self.y1 - y);
        (u.round() as i32, v.round() as i32)
    }
}

/// The scale bar's length: the largest 1, 2 or 5 × 10ᵏ metres that is at most `max` metres.
pub fn scale_bar(max: f64) -> f64 {
    if !(max.is_finite() && max > 0.0) {
        return 1.0;
    }
    let k = max.log10().floor();
    let base = 10f64.powf(k);
    [5.0, 2.0, 1.0]
        .into_iter()
        .map(|m| m * base)
        .find(|l| *l <= max * (1.0 + 1e-12))
        .unwrap_or(base)
}

const SEQUENTIAL: RGBColor = RGBColor(70, 110, 190);
const CLOSURE: RGBColor = RGBColor(215, 50, 40);
const LANDMARK: RGBColor = RGBColor(60, 160, 80);
const POSE: RGBColor = RGBColor(20, 40, 110);
const LINE: RGBColor = RGBColor(230, 130, 20);

fn draw_picture<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    picture: &Picture<'_>,
    params: &RenderParams,
    raster: bool,
) -> Result<f64, RenderError> {
    let bounds = picture.bounds().ok_or(RenderError::Empty)?;
    let view = View::fit(bounds, area.dim_in_pixel(), params.margin);
    if let (Some(grid), true) = (picture.grid, raster) {
        draw_grid(area, grid, &view)?;
    }
    // Landmarks underneath, closures and poses on top: the rarer, the more visible.
    draw_edges(
        area,
        picture,
        &view,
        EdgeClass::Landmark,
        LANDMARK.mix(0.12),
    )?;
    for p in picture.points.values() {
        let q = view.px(p.x, p.y);
        area.draw(&Cross::new(q, 3, LANDMARK.stroke_width(1)))
            .map_err(draw_err)?;
    }
    for [a, b] in picture.lines.values() {
        let seg = vec![view.px(a.x, a.y), view.px(b.x, b.y)];
        area.draw(&PathElement::new(seg, LINE.stroke_width(2)))
            .map_err(draw_err)?;
    }
    draw_edges(
        area,
        picture,
        &view,
        EdgeClass::Sequential,
        SEQUENTIAL.mix(0.9),
    )?;
    draw_edges(
        area,
        picture,
        &view,
        EdgeClass::LoopClosure,
        CLOSURE.mix(0.45),
    )?;
    let path: Vec<(i32, i32)> = picture
        .poses
        .values()
        .map(|p| view.px(p.x(), p.y()))
        .collect();
    if !picture.edges.iter().any(|e| e.2 == EdgeClass::Sequential) {
        area.draw(&PathElement::new(path.clone(), SEQUENTIAL.stroke_width(1)))
            .map_err(draw_err)?;
    }
    if picture.poses.len() <= params.max_pose_dots {
        for q in &path {
            area.draw(&Circle::new(*q, params.pose_radius, POSE.filled()))
                .map_err(draw_err)?;
        }
    }
    draw_scale(area, &view, raster)
}

fn draw_edges<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    picture: &Picture<'_>,
    view: &View,
    class: EdgeClass,
    colour: RGBAColor,
) -> Result<(), RenderError> {
    let style = ShapeStyle::from(&colour).stroke_width(1);
    for (a, b, c) in &picture.edges {
        if *c != class {
            continue;
        }
        if let (Some(p), Some(q)) = (picture.position(*a), picture.position(*b)) {
            let seg = vec![view.px(p.0, p.1), view.px(q.0, q.1)];
            area.draw(&PathElement::new(seg, style)).map_err(draw_err)?;
        }
    }
    Ok(())
}

fn draw_scale<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    view: &View,
    raster: bool,
) -> Result<f64, RenderError> {
    let (w, h) = area.dim_in_pixel();
    let length = scale_bar(0.25 * w as f64 / view.scale);
    let pixels = (length * view.scale).round() as i32;
    let (u, v) = (12, h as i32 - 12);
    let style = BLACK.stroke_width(2);
    for seg in [
        vec![(u, v), (u + pixels, v)],
        vec![(u, v - 5), (u, v + 1)],
        vec![(u + pixels, v - 5), (u + pixels, v + 1)],
    ] {
        area.draw(&PathElement::new(seg, style)).map_err(draw_err)?;
    }
    // Text needs a font only a vector image can name without shipping one.
    if !raster {
        let label = format!("{} m", format_metres(length));
        area.draw(&Text::new(label, (u, v - 22), ("sans-serif", 14)))
            .map_err(draw_err)?;
    }
    Ok(length)
}

fn format_metres(m: f64) -> String {
    let s = format!("{m:.6}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// The grid's shades, cell by cell (occupied dark, free white, unknown grey).
fn draw_grid<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    grid: &OccupancyGrid,
    view: &View,
) -> Result<(), RenderError> {
    let (gw, gh) = grid.size();
    let shades = grid.shades();
    let (r, o) = (grid.resolution(), grid.origin());
    let (w, h) = area.dim_in_pixel();
    // Pixel by pixel: the cell under each pixel's centre (nearest), so any zoom works.
    for v in 0..h as i32 {
        for u in 0..w as i32 {
            let x = view.x0 + (u as f64 + 0.5 - view.u0) / view.scale;
            let y = view.y1 - (v as f64 + 0.5 - view.v0) / view.scale;
            let (i, j) = ((x - o.x) / r, (y - o.y) / r);
            if !(i >= 0.0 && j >= 0.0 && (i as usize) < gw && (j as usize) < gh) {
                continue;
            }
            // Rows from the top, as the PGM has them.
            let s = shades[(gh - 1 - j as usize) * gw + i as usize];
            if s == 254 {
                continue;
            }
            area.draw_pixel((u, v), &RGBColor(s, s, s))
                .map_err(draw_err)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scale_bar_is_round_and_at_most_the_room() {
        assert_eq!(scale_bar(7.3), 5.0);
        assert_eq!(scale_bar(2.0), 2.0);
        assert_eq!(scale_bar(19.0), 10.0);
        assert_eq!(scale_bar(0.034), 0.02);
        assert_eq!(scale_bar(-1.0), 1.0);
    }

    #[test]
    fn view_keeps_the_aspect_and_centres() {
        // A 10 × 2 box in a 100 × 100 panel without margin: scale 10, centred vertically.
        let v = View::fit((0.0, 0.0, 10.0, 2.0), (100, 100), 0.0);
        assert_eq!(v.px(0.0, 2.0), (0, 40));
        assert_eq!(v.px(10.0, 0.0), (100, 60));
        assert_eq!(v.px(5.0, 1.0), (50, 50));
    }
}
