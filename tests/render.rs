//! `flatsam render`: images of the right size, with edges where the geometry puts them, the
//! same picture from a file's vertices and from its edges alone, and bad requests refused.

mod common;
use common::{flatsam, temp_dir};
use std::path::Path;

/// A 10 m square of four poses, three sequential edges and a closure from the last to the first;
/// with or without vertices (the edges are exact, so the initial estimate is the vertices).
fn square(vertices: bool) -> String {
    let info = "100 0 0 100 0 100";
    let mut s = String::new();
    if vertices {
        s += "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 10 0 1.5707963267948966\n";
        s += "VERTEX_SE2 2 10 10 3.141592653589793\nVERTEX_SE2 3 0 10 -1.5707963267948966\n";
    }
    for (a, b) in [(0, 1), (1, 2), (2, 3), (3, 0)] {
        s += &format!("EDGE_SE2 {a} {b} 10 0 1.5707963267948966 {info}\n");
    }
    s
}

fn decode(path: &Path) -> (u32, u32, Vec<u8>) {
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb);
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

fn pixel(img: &(u32, u32, Vec<u8>), u: u32, v: u32) -> (i32, i32, i32) {
    let i = 3 * (v * img.0 + u) as usize;
    (img.2[i] as i32, img.2[i + 1] as i32, img.2[i + 2] as i32)
}

fn run(args: &[&str]) -> std::process::Output {
    let o = flatsam(args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    o
}

#[test]
fn png_has_its_size_and_the_edges_where_the_poses_are() {
    let dir = temp_dir("render-png");
    let g = dir.join("square.g2o");
    std::fs::write(&g, square(true)).unwrap();
    let out = dir.join("square.png");
    let (g, o) = (g.to_str().unwrap(), out.to_str().unwrap());
    run(&["render", g, "-o", o, "--size", "200x200"]);
    let img = decode(&out);
    assert_eq!((img.0, img.1), (200, 200));
    // Margin 8 px, scale 18.4 px/m: world (x, y) at (8 + 18.4 x, 8 + 18.4 (10 − y)).
    let (r, gr, b) = pixel(&img, 100, 192); // middle of the sequential edge 0 → 1
    assert!(
        b > r + 50 && b > gr + 30,
        "sequential edge is blue: {r} {gr} {b}"
    );
    let (r, gr, b) = pixel(&img, 8, 100); // middle of the closure 3 → 0
    assert!(r > gr + 50 && r > b + 50, "closure is red: {r} {gr} {b}");
    assert_eq!(
        pixel(&img, 100, 100),
        (255, 255, 255),
        "the square's inside is empty"
    );

    // Two graphs side by side: twice as wide, the right panel the same as the left.
    let two = dir.join("two.png");
    run(&[
        "render",
        g,
        g,
        "-o",
        two.to_str().unwrap(),
        "--size",
        "200x200",
    ]);
    let img2 = decode(&two);
    assert_eq!((img2.0, img2.1), (400, 200));
    for (u, v) in [(100, 192), (8, 100), (100, 100), (192, 8)] {
        assert_eq!(pixel(&img2, u, v), pixel(&img, u, v));
        assert_eq!(pixel(&img2, u + 200, v), pixel(&img, u, v));
    }
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_file_of_edges_is_drawn_at_its_initial_estimate() {
    let dir = temp_dir("render-edges");
    let (with, without) = (dir.join("with.g2o"), dir.join("without.g2o"));
    std::fs::write(&with, square(true)).unwrap();
    std::fs::write(&without, square(false)).unwrap();
    let (a, b) = (dir.join("a.png"), dir.join("b.png"));
    run(&["render", with.to_str().unwrap(), "-o", a.to_str().unwrap()]);
    run(&[
        "render",
        without.to_str().unwrap(),
        "-o",
        b.to_str().unwrap(),
    ]);
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn svg_has_its_size_and_a_labelled_scale_bar() {
    let dir = temp_dir("render-svg");
    let g = dir.join("square.g2o");
    std::fs::write(&g, square(true)).unwrap();
    let out = dir.join("square.svg");
    let o = run(&[
        "render",
        g.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--size",
        "300x200",
    ]);
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.starts_with("<svg"), "{}", &text[..40]);
    assert!(text.contains("width=\"300\"") && text.contains("height=\"200\""));
    // 300 px across a 10 m box fitted in 200 − 16 px: 18.4 px/m; a quarter of the width is
    // 4.1 m, so the bar is 2 m.
    assert!(text.contains("2 m"), "scale label");
    assert!(String::from_utf8_lossy(&o.stdout).contains("scale bar 2 m"));
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn bad_requests_are_refused_and_write_nothing() {
    let dir = temp_dir("render-bad");
    let g = dir.join("square.g2o");
    std::fs::write(&g, square(true)).unwrap();
    let g = g.to_str().unwrap();
    for (out, extra) in [
        ("square.jpg", vec![]),
        ("square.png", vec!["--size", "0x100"]),
        ("square.png", vec!["--size", "big"]),
    ] {
        let path = dir.join(out);
        let mut args = vec!["render", g, "-o", path.to_str().unwrap()];
        args.extend(extra);
        let o = flatsam(&args);
        assert_eq!(o.status.code(), Some(2), "{out}");
        assert!(!path.exists());
    }
    // Rendering over its input is refused and the input kept.
    let o = flatsam(&["render", g, "-o", g]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(std::fs::read_to_string(g).unwrap(), square(true));
    // A missing input: exit 2, nothing written.
    let out = dir.join("missing.png");
    let o = flatsam(&["render", "/nonexistent.g2o", "-o", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(!out.exists());
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_line_landmark_is_drawn_between_its_end_points() {
    // a square of poses and one line, x = 5, between its fixed end points (5, 2) and (5, 8)
    let text = square(true)
        + "VERTEX_XY 20 5 2\nVERTEX_XY 21 5 8\nFIX 20 21\nVERTEX_LINE2D 10 0 5 20 21\n\
           EDGE_SE2_LINE2D 0 10 0 5 100 0 100\n";
    let dir = temp_dir("render-lines");
    let g = dir.join("lines.g2o");
    std::fs::write(&g, text).unwrap();
    let out = dir.join("lines.png");
    run(&[
        "render",
        g.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--size",
        "200x200",
    ]);
    let img = decode(&out);
    // world (x, y) at (8 + 18.4 x, 8 + 18.4 (10 − y)): the line's middle (5, 5) is orange, the
    // point beyond its end (5, 9) is not
    let (r, gr, b) = pixel(&img, 100, 100);
    assert!(
        r > 200 && gr > 100 && gr < 160 && b < 60,
        "line is orange: {r} {gr} {b}"
    );
    assert_eq!(
        pixel(&img, 100, 26),
        (255, 255, 255),
        "nothing beyond the line's end"
    );
}
