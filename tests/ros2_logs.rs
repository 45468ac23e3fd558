//! ROS 2 bags in MCAP: the bundled fixture (values cross-checked with the Python `mcap` +
//! `mcap-ros2-support` readers, not with this parser), a bag written here and read back, and
//! undecodable or cut input.
#![cfg(feature = "mcap")]

mod common;
use common::laser::{close, laser, lenient, strict};
use common::temp_dir;
use flatsam::io::parse_mcap;
use flatsam::io::read_laser_log;
use flatsam::io::ros2::{encode, msg, LASER_SCAN_SCHEMA, ODOMETRY_SCHEMA};
use std::collections::BTreeMap;

#[test]
fn apex_fixture() {
    let log = read_laser_log(&laser("test_bag_mcap.mcap"), &strict()).unwrap();
    // Python mcap-ros2-support: 188 messages; LaserScan at 0-based 47 and 141, Odometry at
    // 32 and 126; every other message is of another schema
    assert_eq!(log.scans.len(), 2);
    assert_eq!(log.odometry.len(), 2);
    assert_eq!(log.other_records.values().sum::<usize>(), 184);
    let idx: Vec<usize> = log.scans.iter().map(|s| s.source_index).collect();
    assert_eq!(idx, vec![48, 142]);
    let s = &log.scans[0];
    // header.stamp = 1749315324 s + 962061056 ns
    assert!(close(s.stamp - 1749315324.0, 0.962061056, 1e-6));
    assert!(close(log.scans[1].stamp - 1749315325.0, 0.01366912, 1e-6));
    assert_eq!(s.scan.ranges(), &[1.0, 2.0, 3.0, 4.0, 5.0]);
    assert_eq!(s.scan.angles()[0], -1.57f32 as f64);
    assert!(close(
        s.scan.angles()[1] - s.scan.angles()[0],
        0.01f32 as f64,
        1e-12
    ));
    assert_eq!(s.scan.range_min(), 0.1f32 as f64);
    assert_eq!(s.scan.range_max(), 10.0);
    assert_eq!(s.scan.valid_count(), 5);
    assert!(s.odom.is_none());
    let o = &log.odometry[0];
    assert_eq!(o.source_index, 33);
    assert!(close(o.stamp - 1749315324.0, 0.9374016, 1e-6));
    assert!(close(
        log.odometry[1].stamp - 1749315325.0,
        0.01333632,
        1e-6
    ));
    assert_eq!((o.pose.x(), o.pose.y(), o.pose.theta()), (1.0, 2.0, 0.0));
    assert_eq!(o.velocity, Some((1.0, 0.1)));
}

struct Bag {
    w: mcap::Writer<std::io::Cursor<Vec<u8>>>,
    scan: u16,
    odom: u16,
    seq: u32,
}
impl Bag {
    fn new() -> Bag {
        let mut w = mcap::WriteOptions::new()
            .profile("ros2")
            .create(std::io::Cursor::new(Vec::new()))
            .unwrap();
        let none = BTreeMap::new();
        let s = w.add_schema(LASER_SCAN_SCHEMA, "ros2msg", b"").unwrap();
        let scan = w.add_channel(s, "/scan", "cdr", &none).unwrap();
        let o = w.add_schema(ODOMETRY_SCHEMA, "ros2msg", b"").unwrap();
        let odom = w.add_channel(o, "/odom", "cdr", &none).unwrap();
        Bag {
            w,
            scan,
            odom,
            seq: 0,
        }
    }
    fn put(&mut self, channel: u16, log_time: u64, data: &[u8]) {
        self.seq += 1;
        let h = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.seq,
            log_time,
            publish_time: log_time,
        };
        self.w.write_to_known_channel(&h, data).unwrap();
    }
    fn bytes(mut self) -> Vec<u8> {
        self.w.finish().unwrap();
        self.w.into_inner().into_inner()
    }
}

fn scan_msg(ranges: Vec<f32>, stamp: msg::Time) -> msg::LaserScan {
    msg::LaserScan {
        header: msg::Header {
            stamp,
            frame_id: msg::RosString("laser".into()),
        },
        angle_min: -0.5,
        angle_max: 0.5,
        angle_increment: 0.25,
        range_min: 0.1,
        range_max: 20.0,
        ranges,
        ..Default::default()
    }
}

#[test]
fn written_bag_reads_back() {
    let mut bag = Bag::new();
    let ranges = vec![
        1.0,
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        0.05,
        30.0,
        2.0,
    ];
    let scan = scan_msg(ranges, msg::Time { sec: 0, nanosec: 0 });
    bag.put(bag.scan, 7_500_000_000, &encode(&scan).unwrap());
    let yaw: f64 = 0.7;
    let odom = msg::Odometry {
        header: msg::Header {
            stamp: msg::Time {
                sec: 12,
                nanosec: 250_000_000,
            },
            frame_id: msg::RosString("odom".into()),
        },
        child_frame_id: msg::RosString("base_link".into()),
        pose: msg::PoseWithCovariance {
            pose: msg::Pose {
                position: msg::Point {
                    x: 3.0,
                    y: -1.0,
                    z: 0.5,
                },
                orientation: msg::Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: (yaw / 2.0).sin(),
                    w: (yaw / 2.0).cos(),
                },
            },
            covariance: msg::Covariance([0.25; 36]),
        },
        twist: msg::TwistWithCovariance {
            twist: msg::Twist {
                linear: msg::Point {
                    x: 0.4,
                    y: 0.0,
                    z: 0.0,
                },
                angular: msg::Point {
                    x: 0.0,
                    y: 0.0,
                    z: -0.2,
                },
            },
            covariance: msg::Covariance::default(),
        },
    };
    bag.put(bag.odom, 1, &encode(&odom).unwrap());
    let bytes = bag.bytes();
    let log = parse_mcap(&bytes, "mem.mcap", &strict()).unwrap();
    assert_eq!((log.scans.len(), log.odometry.len()), (1, 1));
    let s = &log.scans[0];
    assert_eq!(s.stamp, 7.5); // zero header stamp: the log time
    assert_eq!(s.source_index, 1);
    assert_eq!(s.scan.angles(), &[-0.5, -0.25, 0.0, 0.25, 0.5, 0.75, 1.0]);
    assert_eq!(s.scan.valid_count(), 2);
    assert_eq!(log.anomalies.max_range_beams, 2); // inf, 30 > 20
    assert_eq!(log.anomalies.invalid_beams, 3); // NaN, -inf, 0.05 < 0.1
    assert!(s.scan.ranges()[1].is_nan());
    let o = &log.odometry[0];
    assert_eq!(o.stamp, 12.25);
    assert!(close(o.pose.theta(), 0.7, 1e-12));
    assert_eq!((o.pose.x(), o.pose.y()), (3.0, -1.0));
    assert_eq!(o.velocity, Some((0.4, -0.2)));
    // decoding round-trips the whole message
    let back: msg::Odometry = cdr::deserialize(&encode(&odom).unwrap()).unwrap();
    assert_eq!(back, odom);
    // and the file is found by its magic under any name
    let dir = temp_dir("mcap-magic");
    let p = dir.join("bag.bin");
    std::fs::write(&p, &bytes).unwrap();
    let again = read_laser_log(&p, &strict()).unwrap(); // (NaN ranges: compare the rest)
    assert_eq!(
        (again.odometry, again.anomalies),
        (log.odometry, log.anomalies)
    );
    assert_eq!(again.scans[0].stamp, 7.5);
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn undecodable_message_is_an_error_or_skipped() {
    let mut bag = Bag::new();
    let good = encode(&scan_msg(vec![1.0, 2.0], msg::Time { sec: 1, nanosec: 0 })).unwrap();
    bag.put(bag.scan, 1, &good);
    bag.put(bag.scan, 2, &good[..good.len() - 6]); // cut inside the ranges
    let mut bad_layout = scan_msg(vec![1.0], msg::Time { sec: 2, nanosec: 0 });
    bad_layout.range_max = -1.0;
    bag.put(bag.scan, 3, &encode(&bad_layout).unwrap());
    bag.put(bag.odom, 4, b"\x00\x01\x00\x00");
    let bytes = bag.bytes();
    let e = parse_mcap(&bytes, "mem.mcap", &strict())
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with(
            "mem.mcap:2: message 2 on topic /scan (sensor_msgs/msg/LaserScan): undecodable"
        ),
        "{e}"
    );
    let log = parse_mcap(&bytes, "mem.mcap", &lenient()).unwrap();
    assert_eq!(log.scans.len(), 1);
    assert_eq!(log.anomalies.skipped_lines, 3);
    // a bag cut short: an error, or read up to the cut
    let cut = &bytes[..bytes.len() / 2];
    assert!(parse_mcap(cut, "cut.mcap", &strict()).is_err());
    for k in (0..bytes.len()).step_by(7) {
        let _ = parse_mcap(&bytes[..k], "cut.mcap", &lenient());
    }
}
