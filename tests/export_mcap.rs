//! `--mcap`: the bag read back with the mcap crate and decoded from CDR — schemas with their
//! definitions, counts and stamps, the tf chain against the trajectory written beside it, the
//! scans as logged, the grid against the PGM — for `slam` and `scan-odometry`.
#![cfg(feature = "mcap")]

mod common;
use common::laser::laser;
use common::{flatsam, numeric_rows, pgm_size, temp_dir};
use flatsam::io::ros2_msg as msg;
use flatsam::io::{read_laser_log, LogOptions};
use std::collections::BTreeMap;
use std::path::Path;

/// Every message of the bag: topic → (schema name, schema definition, [(log time, CDR)]).
type Topics = BTreeMap<String, (String, String, Vec<(u64, Vec<u8>)>)>;

fn read_bag(path: &Path) -> Topics {
    let bytes = std::fs::read(path).unwrap();
    let mut topics = Topics::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m
            .channel
            .schema
            .as_ref()
            .expect("every channel has a schema");
        assert_eq!(schema.encoding, "ros2msg");
        assert_eq!(m.channel.message_encoding, "cdr");
        let e = topics.entry(m.channel.topic.clone()).or_insert_with(|| {
            let def = String::from_utf8(schema.data.to_vec()).unwrap();
            (schema.name.clone(), def, Vec::new())
        });
        assert_eq!(m.log_time, m.publish_time);
        e.2.push((m.log_time, m.data.to_vec()));
    }
    topics
}

fn decode<T: serde::de::DeserializeOwned>(data: &[u8]) -> T {
    cdr::deserialize(data).unwrap()
}

fn yaw(q: &msg::Quaternion) -> f64 {
    assert!((q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w - 1.0).abs() < 1e-12);
    q.yaw()
}

/// Compose two planar transforms `(x, y, θ)`.
fn compose(a: (f64, f64, f64), b: (f64, f64, f64)) -> (f64, f64, f64) {
    let (s, c) = a.2.sin_cos();
    (a.0 + c * b.0 - s * b.1, a.1 + s * b.0 + c * b.1, a.2 + b.2)
}

fn planar(t: &msg::Transform) -> (f64, f64, f64) {
    assert_eq!(t.translation.z, 0.0);
    (t.translation.x, t.translation.y, yaw(&t.rotation))
}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

fn check_schemas(topics: &Topics) {
    let expected = [
        ("/scan", "sensor_msgs/msg/LaserScan", "float32[] ranges"),
        (
            "/tf",
            "tf2_msgs/msg/TFMessage",
            "MSG: geometry_msgs/TransformStamped",
        ),
        (
            "/tf_static",
            "tf2_msgs/msg/TFMessage",
            "MSG: builtin_interfaces/Time",
        ),
        (
            "/trajectory",
            "nav_msgs/msg/Path",
            "MSG: geometry_msgs/PoseStamped",
        ),
        (
            "/keyframes",
            "nav_msgs/msg/Path",
            "MSG: geometry_msgs/Quaternion",
        ),
        (
            "/map",
            "nav_msgs/msg/OccupancyGrid",
            "MSG: nav_msgs/MapMetaData",
        ),
    ];
    assert_eq!(topics.len(), expected.len(), "{:?}", topics.keys());
    for (topic, name, part) in expected {
        let (schema, def, _) = &topics[topic];
        assert_eq!(schema, name, "{topic}");
        assert!(def.contains(part), "{topic}: {def}");
    }
}

/// The tf chain map → odom → base_link at each scan, against `t x y θ` poses.
fn check_tf_against(topics: &Topics, poses: &[(f64, f64, f64, f64)]) {
    let tf = &topics["/tf"].2;
    assert_eq!(tf.len(), poses.len());
    for ((time, data), p) in tf.iter().zip(poses) {
        let m: msg::TfMessage = decode(data);
        assert_eq!(m.transforms.len(), 2);
        let (a, b) = (&m.transforms[0], &m.transforms[1]);
        assert_eq!(
            (a.header.frame_id.0.as_str(), a.child_frame_id.0.as_str()),
            ("map", "odom")
        );
        assert_eq!(
            (b.header.frame_id.0.as_str(), b.child_frame_id.0.as_str()),
            ("odom", "base_link")
        );
        assert_eq!(a.header.stamp.nanoseconds(), *time);
        assert!(
            (*time as f64 / 1e9 - p.0).abs() < 2e-6,
            "stamp {time} vs {}",
            p.0
        );
        let chained = compose(planar(&a.transform), planar(&b.transform));
        assert!((chained.0 - p.1).abs() < 2e-6 && (chained.1 - p.2).abs() < 2e-6);
        assert!(wrap(chained.2 - p.3).abs() < 2e-6);
    }
    let times: Vec<u64> = tf.iter().map(|m| m.0).collect();
    assert!(times.windows(2).all(|w| w[0] < w[1]), "stamps in order");
}

fn read_poses(path: &Path) -> Vec<(f64, f64, f64, f64)> {
    numeric_rows(path)
        .into_iter()
        .map(|f| (f[0], f[1], f[2], f[3]))
        .collect()
}

/// The scans are the log's, beam for beam.
fn check_scans(topics: &Topics, log: &Path) {
    let log = read_laser_log(log, &LogOptions::default()).unwrap();
    let by_stamp: BTreeMap<u64, &flatsam_factors::LaserScan> = log
        .scans
        .iter()
        .map(|s| (msg::Time::from_seconds(s.stamp).nanoseconds(), &s.scan))
        .collect();
    for (time, data) in &topics["/scan"].2 {
        let m: msg::LaserScan = decode(data);
        assert_eq!(m.header.frame_id.0, "laser");
        let logged = by_stamp[time];
        assert_eq!(m.ranges.len(), logged.len());
        for (r, l) in m.ranges.iter().zip(logged.ranges()) {
            assert_eq!(*r, *l as f32);
        }
        let last = m.angle_min as f64 + (m.ranges.len() - 1) as f64 * m.angle_increment as f64;
        assert!((last - logged.angles()[logged.len() - 1]).abs() < 1e-5);
        assert!((m.angle_max as f64 - last).abs() < 1e-5);
    }
}

/// The grid is the PGM's: same size, occupied where the PGM is black, unknown where grey.
fn check_grid(topics: &Topics, pgm: &[u8]) {
    let m: msg::OccupancyGrid = decode(&topics["/map"].2[0].1);
    let (w, h) = pgm_size(pgm);
    assert_eq!((m.info.width as usize, m.info.height as usize), (w, h));
    assert_eq!(m.data.len(), w * h);
    let shades = &pgm[pgm.len() - w * h..];
    let (mut occupied, mut unknown) = (0, 0);
    for (k, v) in m.data.iter().enumerate() {
        let (row, col) = (k / w, k % w);
        let shade = shades[(h - 1 - row) * w + col]; // PGM rows from the top
        if shade == 0 {
            assert!(*v > 65, "cell {k}: {v} where the PGM is occupied");
            occupied += 1;
        }
        if *v == -1 {
            assert_eq!(shade, 205);
            unknown += 1;
        }
    }
    assert!(
        occupied > 100 && unknown > 0,
        "{occupied} occupied, {unknown} unknown"
    );
}

#[test]
fn slam_bag_reads_back() {
    let dir = temp_dir("export-mcap-slam");
    let log = laser("aces-head.clf");
    let out = dir.join("aces.g2o");
    let bag = dir.join("aces.mcap");
    let o = flatsam(&[
        "slam",
        log.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--mcap",
        bag.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let topics = read_bag(&bag);
    check_schemas(&topics);
    let traj = read_poses(&out.with_extension("traj"));
    assert_eq!(topics["/scan"].2.len(), traj.len());
    assert_eq!(report["mcap"]["messages"]["/scan"], traj.len());
    assert_eq!(
        report["mcap"]["bytes"],
        std::fs::metadata(&bag).unwrap().len()
    );
    check_tf_against(&topics, &traj);
    check_scans(&topics, &log);
    let path: msg::Path = decode(&topics["/trajectory"].2[0].1);
    assert_eq!(path.poses.len(), traj.len());
    let keyframes: msg::Path = decode(&topics["/keyframes"].2[0].1);
    assert_eq!(
        keyframes.poses.len() as u64,
        report["keyframes"].as_u64().unwrap()
    );
    check_grid(&topics, &std::fs::read(out.with_extension("pgm")).unwrap());
    // the laser's mounting, once
    let s: msg::TfMessage = decode(&topics["/tf_static"].2[0].1);
    assert_eq!(s.transforms[0].child_frame_id.0, "laser");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn scan_odometry_bag_has_the_keyframes_at_the_graph_poses() {
    let dir = temp_dir("export-mcap-so");
    let log = laser("aces-head.clf");
    let out = dir.join("aces.g2o");
    let bag = dir.join("aces.mcap");
    let o = flatsam(&[
        "scan-odometry",
        log.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--mcap",
        bag.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let topics = read_bag(&bag);
    check_schemas(&topics);
    let g = flatsam::io::read_graph(&out, &flatsam::io::ReadOptions::default()).unwrap();
    let stamps: Vec<f64> = read_stamps(&out.with_extension("stamps"));
    let poses: Vec<(f64, f64, f64, f64)> = g
        .poses
        .values()
        .zip(&stamps)
        .map(|(p, t)| (*t, p.x(), p.y(), p.theta()))
        .collect();
    check_tf_against(&topics, &poses);
    check_scans(&topics, &log);
    std::fs::remove_dir_all(dir).unwrap();
}

fn read_stamps(path: &Path) -> Vec<f64> {
    numeric_rows(path).into_iter().map(|f| f[1]).collect()
}

#[test]
fn a_bag_name_must_end_in_mcap_and_nothing_is_written_otherwise() {
    let dir = temp_dir("export-mcap-bad");
    let out = dir.join("aces.g2o");
    let bag = dir.join("aces.bag");
    let o = flatsam(&[
        "slam",
        laser("aces-head.clf").to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--mcap",
        bag.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(!bag.exists() && !out.exists());
    std::fs::remove_dir_all(dir).unwrap();
}
