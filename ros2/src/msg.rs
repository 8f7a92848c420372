//! The ROS 2 messages fleetsim speaks, their type names and RIHS01 hashes, and their CDR.

use crate::cdr::{CdrError, Reader, Writer};

/// A message type: its ROS name, its DDS name (what keys and tokens carry) and its
/// RIHS01 type hash (Iron and later; Jazzy, Kilted and Rolling give the same five).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, strum::VariantArray)]
pub enum MsgType {
    Twist,
    TwistStamped,
    Odometry,
    TfMessage,
    LaserScan,
    Clock,
}

impl MsgType {
    /// `pkg/msg/Name`.
    pub fn ros_name(self) -> &'static str {
        match self {
            MsgType::Twist => "geometry_msgs/msg/Twist",
            MsgType::TwistStamped => "geometry_msgs/msg/TwistStamped",
            MsgType::Odometry => "nav_msgs/msg/Odometry",
            MsgType::TfMessage => "tf2_msgs/msg/TFMessage",
            MsgType::LaserScan => "sensor_msgs/msg/LaserScan",
            MsgType::Clock => "rosgraph_msgs/msg/Clock",
        }
    }

    /// `pkg::msg::dds_::Name_`, the form in rmw_zenoh's keys and tokens.
    pub fn dds_name(self) -> &'static str {
        match self {
            MsgType::Twist => "geometry_msgs::msg::dds_::Twist_",
            MsgType::TwistStamped => "geometry_msgs::msg::dds_::TwistStamped_",
            MsgType::Odometry => "nav_msgs::msg::dds_::Odometry_",
            MsgType::TfMessage => "tf2_msgs::msg::dds_::TFMessage_",
            MsgType::LaserScan => "sensor_msgs::msg::dds_::LaserScan_",
            MsgType::Clock => "rosgraph_msgs::msg::dds_::Clock_",
        }
    }

    /// The RIHS01 hash of the type description (REP 2011), as `RIHS01_<hex>`.
    pub fn rihs01(self) -> &'static str {
        match self {
            MsgType::Twist => {
                "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
            }
            MsgType::TwistStamped => {
                "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64"
            }
            MsgType::Odometry => {
                "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0"
            }
            MsgType::TfMessage => {
                "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"
            }
            MsgType::LaserScan => {
                "RIHS01_64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828"
            }
            MsgType::Clock => {
                "RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564"
            }
        }
    }
}

/// builtin_interfaces/msg/Time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// Sim time (s, ≥ 0) as whole seconds and nanoseconds, rounded to the nanosecond.
    pub fn from_secs(t: f64) -> Time {
        let ns = (t.max(0.0) * 1e9).round();
        let ns = if ns.is_finite() { ns as u64 } else { 0 };
        Time {
            sec: i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX),
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }

    pub fn as_secs(self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }

    fn write(&self, w: &mut Writer) {
        w.i32(self.sec);
        w.u32(self.nanosec);
    }

    fn read(r: &mut Reader) -> Result<Self, CdrError> {
        Ok(Time {
            sec: r.i32()?,
            nanosec: r.u32()?,
        })
    }
}

/// std_msgs/msg/Header.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

impl Header {
    fn write(&self, w: &mut Writer) {
        self.stamp.write(w);
        w.string(&self.frame_id);
    }

    fn read(r: &mut Reader) -> Result<Self, CdrError> {
        Ok(Header {
            stamp: Time::read(r)?,
            frame_id: r.string()?,
        })
    }
}

/// geometry_msgs/msg/Vector3 (also Point's layout).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl Vector3 {
    fn write(&self, w: &mut Writer) {
        w.f64(self.x);
        w.f64(self.y);
        w.f64(self.z);
    }

    fn read(r: &mut Reader) -> Result<Self, CdrError> {
        Ok(Vector3 {
            x: r.f64()?,
            y: r.f64()?,
            z: r.f64()?,
        })
    }
}

/// geometry_msgs/msg/Quaternion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Quaternion {
    /// A rotation by `theta` about z.
    pub fn yaw(theta: f64) -> Quaternion {
        let (s, c) = (theta / 2.0).sin_cos();
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: s,
            w: c,
        }
    }

    /// The yaw of a rotation about z.
    pub fn to_yaw(self) -> f64 {
        2.0 * self.z.atan2(self.w)
    }

    fn write(&self, w: &mut Writer) {
        w.f64(self.x);
        w.f64(self.y);
        w.f64(self.z);
        w.f64(self.w);
    }

    fn read(r: &mut Reader) -> Result<Self, CdrError> {
        Ok(Quaternion {
            x: r.f64()?,
            y: r.f64()?,
            z: r.f64()?,
            w: r.f64()?,
        })
    }
}

/// geometry_msgs/msg/Twist.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Twist {
    pub linear: Vector3,
    pub angular: Vector3,
}

impl Twist {
    fn write(&self, w: &mut Writer) {
        self.linear.write(w);
        self.angular.write(w);
    }

    fn read(r: &mut Reader) -> Result<Self, CdrError> {
        Ok(Twist {
            linear: Vector3::read(r)?,
            angular: Vector3::read(r)?,
        })
    }

    pub fn encode(&self) -> Vec<u8> {
        let mut w = Writer::with_capacity(48);
        self.write(&mut w);
        w.finish()
    }

    pub fn decode(bytes: &[u8]) -> Result<Self, CdrError> {
        Twist::read(&mut Reader::new(bytes)?)
    }

    /// A geometry_msgs/msg/TwistStamped's twist (its header dropped).
    pub fn decode_stamped(bytes: &[u8]) -> Result<Self, CdrError> {
        let mut r = Reader::new(bytes)?;
        Header::read(&mut r)?;
        Twist::read(&mut r)
    }
}

/// geometry_msgs/msg/Pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

impl Pose {
    /// A planar pose (x, y, θ) at z = 0.
    pub fn planar(x: f64, y: f64, theta: f64) -> Pose {
        Pose {
            position: Vector3 { x, y, z: 0.0 },
            orientation: Quaternion::yaw(theta),
        }
    }
}

/// nav_msgs/msg/Odometry. Covariances are written as zeros (fleetsim does not estimate
/// them).
#[derive(Debug, Clone, PartialEq)]
pub struct Odometry {
    pub header: Header,
    pub child_frame_id: String,
    pub pose: Pose,
    pub pose_covariance: [f64; 36],
    /// In the child frame.
    pub twist: Twist,
    pub twist_covariance: [f64; 36],
}

impl Odometry {
    pub fn encode(&self) -> Vec<u8> {
        let mut w = Writer::with_capacity(720);
        self.header.write(&mut w);
        w.string(&self.child_frame_id);
        self.pose.position.write(&mut w);
        self.pose.orientation.write(&mut w);
        for c in &self.pose_covariance {
            w.f64(*c);
        }
        self.twist.write(&mut w);
        for c in &self.twist_covariance {
            w.f64(*c);
        }
        w.finish()
    }

    pub fn decode(bytes: &[u8]) -> Result<Self, CdrError> {
        let mut r = Reader::new(bytes)?;
        let header = Header::read(&mut r)?;
        let child_frame_id = r.string()?;
        let pose = Pose {
            position: Vector3::read(&mut r)?,
            orientation: Quaternion::read(&mut r)?,
        };
        let mut pose_covariance = [0.0; 36];
        for c in &mut pose_covariance {
            *c = r.f64()?;
        }
        let twist = Twist::read(&mut r)?;
        let mut twist_covariance = [0.0; 36];
        for c in &mut twist_covariance {
            *c = r.f64()?;
        }
        Ok(Odometry {
            header,
            child_frame_id,
            pose,
            pose_covariance,
            twist,
            twist_covariance,
        })
    }
}

/// geometry_msgs/msg/TransformStamped (its Transform is a translation and a rotation,
/// laid out as a Pose).
#[derive(Debug, Clone, PartialEq)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Pose,
}

/// tf2_msgs/msg/TFMessage.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}

impl TfMessage {
    pub fn encode(&self) -> Vec<u8> {
        let mut w = Writer::with_capacity(16 + 120 * self.transforms.len());
        w.seq_len(self.transforms.len());
        for t in &self.transforms {
            t.header.write(&mut w);
            w.string(&t.child_frame_id);
            t.transform.position.write(&mut w);
            t.transform.orientation.write(&mut w);
        }
        w.finish()
    }

    pub fn decode(bytes: &[u8]) -> Result<Self, CdrError> {
        let mut r = Reader::new(bytes)?;
        // Each transform is at least 4 + 4 + 4 + 4 + 56 bytes.
        let n = r.seq_len(72)?;
        let mut transforms = Vec::with_capacity(n);
        for _ in 0..n {
            transforms.push(TransformStamped {
                header: Header::read(&mut r)?,
                child_frame_id: r.string()?,
                transform: Pose {
                    position: Vector3::read(&mut r)?,
                    orientation: Quaternion::read(&mut r)?,
                },
            });
        }
        Ok(TfMessage { transforms })
    }
}

/// sensor_msgs/msg/LaserScan.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LaserScan {
    pub header: Header,
    pub angle_min: f32,
    pub angle_max: f32,
    pub angle_increment: f32,
    pub time_increment: f32,
    pub scan_time: f32,
    pub range_min: f32,
    pub range_max: f32,
    pub ranges: Vec<f32>,
    pub intensities: Vec<f32>,
}

impl LaserScan {
    pub fn encode(&self) -> Vec<u8> {
        let mut w = Writer::with_capacity(64 + 4 * self.ranges.len());
        self.header.write(&mut w);
        for v in [
            self.angle_min,
            self.angle_max,
            self.angle_increment,
            self.time_increment,
            self.scan_time,
            self.range_min,
            self.range_max,
        ] {
            w.f32(v);
        }
        w.f32s(&self.ranges);
        w.f32s(&self.intensities);
        w.finish()
    }

    pub fn decode(bytes: &[u8]) -> Result<Self, CdrError> {
        let mut r = Reader::new(bytes)?;
        Ok(LaserScan {
            header: Header::read(&mut r)?,
            angle_min: r.f32()?,
            angle_max: r.f32()?,
            angle_increment: r.f32()?,
            time_increment: r.f32()?,
            scan_time: r.f32()?,
            range_min: r.f32()?,
            range_max: r.f32()?,
            ranges: r.f32s()?,
            intensities: r.f32s()?,
        })
    }
}

/// rosgraph_msgs/msg/Clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Clock {
    pub clock: Time,
}

impl Clock {
    pub fn encode(&self) -> Vec<u8> {
        let mut w = Writer::with_capacity(8);
        self.clock.write(&mut w);
        w.finish()
    }

    pub fn decode(bytes: &[u8]) -> Result<Self, CdrError> {
        Ok(Clock {
            clock: Time::read(&mut Reader::new(bytes)?)?,
        })
    }
}
