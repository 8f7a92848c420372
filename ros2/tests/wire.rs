//! The ROS 2 wire format against independent references: CDR bytes written by
//! `rosbags` and a GID by `xxhash` (rosbags_golden.txt, from golden.py), key and token
//! strings from rmw_zenoh's design document, and the bridge's bookkeeping.

#![allow(clippy::unwrap_used)]

use fleetsim_proto::{Command, Frame, RobotSpec, RobotState};
use fleetsim_ros2::graph::{self, data_key, gid, ros_token, Attachment, EntityKind, NodeName};
use fleetsim_ros2::msg::{self, MsgType};
use fleetsim_ros2::{cmd_vel_command, parse_cmd_vel_key, Bridge, Distro, Ros2Config, Topic};

fn golden(name: &str) -> Vec<u8> {
    let text = include_str!("rosbags_golden.txt");
    let hex = text
        .lines()
        .find_map(|l| l.strip_prefix(&format!("{name} ")))
        .unwrap();
    (0..hex.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&hex[i..i + 2], 16).unwrap())
        .collect()
}

fn header(sec: i32, nanosec: u32, frame: &str) -> msg::Header {
    msg::Header {
        stamp: msg::Time { sec, nanosec },
        frame_id: frame.into(),
    }
}

fn twist() -> msg::Twist {
    msg::Twist {
        linear: msg::Vector3 {
            x: 0.5,
            y: 0.0,
            z: 0.0,
        },
        angular: msg::Vector3 {
            x: 0.0,
            y: 0.0,
            z: -0.25,
        },
    }
}

#[test]
fn messages_encode_to_the_bytes_rosbags_writes_and_decode_back() {
    let t = twist();
    assert_eq!(t.encode(), golden("twist"));
    assert_eq!(t.encode().len(), 52);
    assert_eq!(msg::Twist::decode(&golden("twist")).unwrap(), t);

    let odom = msg::Odometry {
        header: header(12, 340_000_000, "a/odom"),
        child_frame_id: "a/base_link".into(),
        pose: msg::Pose::planar(1.5, -2.0, 0.7),
        pose_covariance: [0.0; 36],
        twist: t,
        twist_covariance: [0.0; 36],
    };
    assert_eq!(odom.encode(), golden("odometry"));
    assert_eq!(msg::Odometry::decode(&golden("odometry")).unwrap(), odom);

    let tf = msg::TfMessage {
        transforms: vec![msg::TransformStamped {
            header: header(1, 5, "odom"),
            child_frame_id: "base".into(),
            transform: msg::Pose::planar(1.0, 2.0, 0.7),
        }],
    };
    assert_eq!(tf.encode(), golden("tf"));
    assert_eq!(msg::TfMessage::decode(&golden("tf")).unwrap(), tf);

    let scan = msg::LaserScan {
        header: header(3, 0, "a/lidar"),
        angle_min: -0.5,
        angle_max: 0.5,
        angle_increment: 0.5,
        time_increment: 0.0,
        scan_time: 0.05,
        range_min: 0.05,
        range_max: 10.0,
        ranges: vec![1.25, f32::INFINITY, f32::NEG_INFINITY],
        intensities: vec![],
    };
    assert_eq!(scan.encode(), golden("scan"));
    assert_eq!(msg::LaserScan::decode(&golden("scan")).unwrap(), scan);

    let clock = msg::Clock {
        clock: msg::Time::from_secs(7.25),
    };
    assert_eq!(clock.encode(), golden("clock"));
    assert_eq!(clock.encode().len(), 12);
}

#[test]
fn truncated_or_foreign_payloads_are_errors_not_panics() {
    let good = golden("odometry");
    for n in 0..good.len() {
        assert!(msg::Odometry::decode(&good[..n]).is_err(), "{n} bytes");
    }
    let mut big_endian = golden("twist");
    big_endian[1] = 0x00;
    assert!(msg::Twist::decode(&big_endian).is_err());
    // A zero string length reads as "" (as Fast-CDR reads it).
    let mut w = fleetsim_ros2::cdr::Writer::default();
    w.i32(0);
    w.u32(0);
    w.u32(0);
    let mut stamped = w.finish();
    stamped.extend_from_slice(&[0; 4]); // pad to 8 for the twist
    stamped.extend_from_slice(&twist().encode()[4..]);
    assert_eq!(msg::Twist::decode_stamped(&stamped).unwrap(), twist());
    // A sequence count far beyond the payload.
    let mut tf = golden("tf");
    tf[4..8].copy_from_slice(&u32::MAX.to_le_bytes());
    assert!(msg::TfMessage::decode(&tf).is_err());
}

#[test]
fn sim_time_becomes_seconds_and_nanoseconds() {
    assert_eq!(msg::Time::from_secs(0.0), msg::Time { sec: 0, nanosec: 0 });
    assert_eq!(
        msg::Time::from_secs(3.01),
        msg::Time {
            sec: 3,
            nanosec: 10_000_000
        }
    );
    assert_eq!(
        msg::Time::from_secs(1.999_999_999_9),
        msg::Time { sec: 2, nanosec: 0 }
    );
    assert_eq!(msg::Time::from_secs(f64::NAN), msg::Time::default());
    let q = msg::Quaternion::yaw(-2.5);
    assert!((q.to_yaw() + 2.5).abs() < 1e-15);
}

#[test]
fn keys_tokens_and_gids_follow_rmw_zenoh() {
    // The example of rmw_zenoh's design notes.
    assert_eq!(
        data_key(0, "/robot1/cmd_vel", MsgType::Twist, Distro::Jazzy),
        "0/robot1/cmd_vel/geometry_msgs::msg::dds_::Twist_/\
         RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
    );
    assert_eq!(
        data_key(7, "/clock", MsgType::Clock, Distro::Humble),
        "7/clock/rosgraph_msgs::msg::dds_::Clock_/TypeHashNotSupported"
    );
    let node = NodeName {
        domain: 0,
        zid: "1234".into(),
        nid: 0,
        namespace: "/".into(),
        name: "fleetsim".into(),
    };
    assert_eq!(node.node_token(), "@ros2_lv/0/1234/0/0/NN/%/%/fleetsim");
    assert_eq!(node.fqn(), "/fleetsim");
    let token = node.endpoint_token(
        7,
        EntityKind::Publisher,
        "/robot1/odom",
        MsgType::Odometry,
        Distro::Jazzy,
    );
    assert_eq!(
        token,
        "@ros2_lv/0/1234/0/7/MP/%/%/fleetsim/%robot1%odom/nav_msgs::msg::dds_::Odometry_/\
         RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0/:2:,10:,:,:,,"
    );
    assert_eq!(gid(&token).to_vec(), golden("gid"));
    let ns = NodeName {
        namespace: "/fleet/a".into(),
        ..node
    };
    assert_eq!(
        ns.node_token(),
        "@ros2_lv/0/1234/0/0/NN/%/%fleet%a/fleetsim"
    );
    assert_eq!(ns.fqn(), "/fleet/a/fleetsim");
}

#[test]
fn the_attachment_is_33_bytes_as_zenoh_ext_serializes_it() {
    let a = Attachment {
        sequence_number: 1,
        source_timestamp: 2,
        gid: std::array::from_fn(|i| i as u8),
    };
    let bytes = a.encode();
    // What Python's zenoh.ext.z_serialize((Int64(1), Int64(2), bytes(range(16)))) gives.
    let want = "0100000000000000020000000000000010000102030405060708090a0b0c0d0e0f";
    let hex: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
    assert_eq!(hex, want);
    assert_eq!(Attachment::decode(&bytes), Some(a));
    assert_eq!(Attachment::decode(&bytes[..32]), None);
}

#[test]
fn robot_ids_become_ros_names() {
    assert_eq!(ros_token("diff"), "diff");
    assert_eq!(ros_token("robot-7.b"), "robot_7_b");
    assert_eq!(ros_token("7up"), "_7up");
    assert!(graph::valid_namespace("/a/b_2"));
    assert!(!graph::valid_namespace("a"));
    assert!(!graph::valid_namespace("/a//b"));
    assert!(!graph::valid_namespace("/2a"));
}

#[test]
fn the_ros2_table_parses_with_defaults_and_refuses_bad_values_by_field() {
    let c: Ros2Config = toml::from_str("").unwrap();
    assert_eq!(c, Ros2Config::default());
    assert_eq!(c.namespace_of("robot-7"), "/robot_7");
    assert!(c.validate().is_ok());
    let c: Ros2Config = toml::from_str(
        "domain_id = 9\nnamespace = \"/fleet/{id}\"\ntopics = [\"odom\"]\ndistro = \"humble\"",
    )
    .unwrap();
    assert_eq!(c.namespace_of("a"), "/fleet/a");
    assert!(c.has(Topic::Odom) && !c.has(Topic::Tf));
    assert!(toml::from_str::<Ros2Config>("domian_id = 1").is_err());
    let c: Ros2Config = toml::from_str("cmd_vel_type = \"twist_stamped\"").unwrap();
    let mut b = Bridge::new(c, "z".into(), "s0");
    let tokens = b.add(&robot("k", false)).unwrap();
    assert!(
        tokens
            .iter()
            .any(|t| t.contains("/MS/") && t.contains("TwistStamped_/RIHS01_5f0f")),
        "{tokens:#?}"
    );
    for (text, field) in [
        ("domain_id = 233", "ros2.domain_id"),
        ("namespace = \"/robots\"", "ros2.namespace"),
        ("namespace = \"{id}\"", "ros2.namespace"),
        ("node = \"my-node\"", "ros2.node"),
        ("world_frame = \"/map\"", "ros2.world_frame"),
    ] {
        let c: Ros2Config = toml::from_str(text).unwrap();
        let e = c.validate().unwrap_err();
        assert!(e.message.contains(field), "{text}: {e}");
    }
}

#[test]
fn cmd_vel_keys_and_payloads_become_twist_commands() {
    let key = data_key(0, "/fleet/a/cmd_vel", MsgType::Twist, Distro::Jazzy);
    assert_eq!(
        parse_cmd_vel_key(0, &key),
        Some(("/fleet/a".to_string(), MsgType::Twist))
    );
    assert_eq!(parse_cmd_vel_key(1, &key), None);
    let stamped = format!(
        "3/a/cmd_vel/{}/TypeHashNotSupported",
        MsgType::TwistStamped.dds_name()
    );
    assert_eq!(
        parse_cmd_vel_key(3, &stamped),
        Some(("/a".to_string(), MsgType::TwistStamped))
    );
    assert_eq!(
        cmd_vel_command(MsgType::Twist, &twist().encode()).unwrap(),
        Command::Twist {
            vx: 0.5,
            vy: 0.0,
            omega: -0.25
        }
    );
    let mut w = fleetsim_ros2::cdr::Writer::default();
    w.i32(1);
    w.u32(2);
    w.string("base");
    for v in [0.5, 0.0, 0.0, 0.0, 0.0, -0.25] {
        w.f64(v); // aligned to 8 after the 17-byte header
    }
    let stamped = w.finish();
    assert_eq!(stamped.len(), 4 + 24 + 48);
    assert_eq!(
        cmd_vel_command(MsgType::TwistStamped, &stamped).unwrap(),
        Command::Twist {
            vx: 0.5,
            vy: 0.0,
            omega: -0.25
        }
    );
    let mut nan = twist();
    nan.angular.z = f64::NAN;
    assert!(cmd_vel_command(MsgType::Twist, &nan.encode()).is_err());
    assert!(cmd_vel_command(MsgType::Twist, &[0, 1, 0, 0]).is_err());
    assert!(cmd_vel_command(MsgType::Twist, &vec![0; 1 << 20]).is_err());
}

fn robot(id: &str, lidar: bool) -> RobotSpec {
    let sensors = if lidar {
        r#"[{"type":"lidar","id":"front","pose":[0.1,0.0,0.0],"fov":1.0,"beams":3,
            "range_min":0.05,"range_max":5.0,"rate_hz":10.0}]"#
    } else {
        "[]"
    };
    serde_json::from_str(&format!(
        r#"{{"id":"{id}","pose":{{"x":0,"y":0,"theta":0}},
            "drive":{{"type":"differential","wheel_separation":0.4,"wheel_radius":0.05}},
            "sensors":{sensors}}}"#
    ))
    .unwrap()
}

#[test]
fn the_bridge_plans_nodes_and_numbers_each_publishers_samples() {
    let mut b = Bridge::new(Ros2Config::default(), "abc".into(), "s-0");
    assert_eq!(
        b.world_tokens()[0],
        "@ros2_lv/0/abc/0/0/NN/%/%/fleetsim_s_0"
    );
    assert_eq!(b.world_tokens().len(), 3, "NN, /tf and /clock");
    let tokens = b.add(&robot("r-1", true)).unwrap();
    // NN, cmd_vel, odom, ground_truth, scan.
    assert_eq!(tokens.len(), 5, "{tokens:#?}");
    assert!(tokens[0].ends_with("/NN/%/%r_1/fleetsim"));
    assert!(tokens
        .iter()
        .any(|t| t.contains("/MP/%/%r_1/fleetsim/%r_1%scan/")));
    assert!(b.add(&robot("r-1", false)).is_none(), "already a node");
    assert!(
        b.add(&robot("r.1", false)).is_none(),
        "its namespace /r_1 is taken"
    );
    assert_eq!(b.routes().lock().unwrap().get("/r_1").unwrap(), "r-1");

    let state = |t: f64| -> RobotState {
        serde_json::from_str(&format!(
            r#"{{"id":"r-1","time":{t},"pose":{{"x":1.0,"y":2.0,"theta":0.5}},
                "twist":{{"vx":0.1,"vy":0.0,"omega":0.2}},
                "drive":{{"type":"differential","wheel_speeds":[0,0],"wheel_angles":[0,0]}}}}"#
        ))
        .unwrap()
    };
    let frame = |t: f64| Frame {
        server: "s-0".into(),
        step: 1,
        time: t,
        robots: vec![state(t)],
        odometry: Vec::new(),
        scans: Vec::new(),
    };
    let first = b.tick(&frame(0.01), &[], &[], 5);
    let keys: Vec<&str> = first.iter().map(|s| s.key.as_str()).collect();
    assert_eq!(keys.len(), 4, "odom, ground_truth, /tf, /clock: {keys:?}");
    assert!(keys[0].starts_with("0/r_1/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_"));
    let second = b.tick(&frame(0.02), &[], &[], 6);
    for (a, z) in first.iter().zip(&second) {
        let (a, z) = (
            Attachment::decode(&a.attachment).unwrap(),
            Attachment::decode(&z.attachment).unwrap(),
        );
        assert_eq!((a.sequence_number, z.sequence_number), (1, 2));
        assert_eq!(a.gid, z.gid);
        assert_eq!(z.source_timestamp, 6);
    }
    let odom = msg::Odometry::decode(&second[0].payload).unwrap();
    assert_eq!(odom.header.stamp, msg::Time::from_secs(0.02));
    assert_eq!(
        (odom.header.frame_id.as_str(), odom.child_frame_id.as_str()),
        ("r_1/odom", "r_1/base_link")
    );
    assert_eq!(odom.pose.position.x, 1.0);
    assert_eq!(odom.twist.angular.z, 0.2);
    let tf = msg::TfMessage::decode(&second[2].payload).unwrap();
    assert_eq!(
        tf.transforms.len(),
        2,
        "odom → base_link, base_link → front"
    );
    assert_eq!(tf.transforms[1].child_frame_id, "r_1/front");
    assert_eq!(tf.transforms[1].transform.position.x, 0.1);

    assert_eq!(b.remove("r-1").len(), 5);
    assert!(b.remove("r-1").is_empty());
    assert!(b.routes().lock().unwrap().is_empty());
    assert_eq!(
        b.tick(&frame(0.03), &[], &[], 7).len(),
        1,
        "only /clock is left"
    );
}
