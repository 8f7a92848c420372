//! The `[ros2]` table of a fleet config: which robots become ROS 2 nodes, where, and
//! with which topics.

use crate::graph::{valid_namespace, valid_token};
use fleetsim_proto::{ErrorCode, ProtoError};
use serde::{Deserialize, Serialize};

/// Highest ROS domain id (ROS 2's documented range is 0 to 232).
pub const MAX_DOMAIN_ID: u32 = 232;

/// The ROS distribution whose type hashes the keys and tokens carry.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, strum::VariantNames,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum Distro {
    /// No type hashes: keys and tokens carry `TypeHashNotSupported`.
    Humble,
    /// RIHS01 type hashes, as Iron, Jazzy, Kilted and Rolling compute them.
    Iron,
    #[default]
    Jazzy,
    Kilted,
    Rolling,
}

impl Distro {
    /// The hash field of `ty`'s keys and tokens.
    pub fn type_hash(self, ty: crate::MsgType) -> &'static str {
        match self {
            Distro::Humble => "TypeHashNotSupported",
            _ => ty.rihs01(),
        }
    }
}

/// A topic fleetsim can offer per robot (or per server, for `tf` and `clock`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, strum::VariantArray)]
#[serde(rename_all = "snake_case")]
pub enum Topic {
    /// `<ns>/cmd_vel` (geometry_msgs/msg/Twist, TwistStamped also taken) → `twist`.
    CmdVel,
    /// `<ns>/odom` (nav_msgs/msg/Odometry): the encoder estimate, else ground truth.
    Odom,
    /// `<ns>/ground_truth` (nav_msgs/msg/Odometry) in the world frame.
    GroundTruth,
    /// `/tf` (tf2_msgs/msg/TFMessage): `<ns>/odom` → `<ns>/base_link` and
    /// `<ns>/base_link` → `<ns>/<sensor>` for every robot, one message per publish tick.
    Tf,
    /// `<ns>/scan` (sensor_msgs/msg/LaserScan) for a robot's first lidar,
    /// `<ns>/scan_<sensor id>` for each further one; frame `<ns>/<sensor id>`.
    Scan,
    /// `/clock` (rosgraph_msgs/msg/Clock): sim time, each publish tick and lockstep step.
    Clock,
}

impl Topic {
    /// The topic's name as the config writes it.
    pub fn name(self) -> &'static str {
        match self {
            Topic::CmdVel => "cmd_vel",
            Topic::Odom => "odom",
            Topic::GroundTruth => "ground_truth",
            Topic::Tf => "tf",
            Topic::Scan => "scan",
            Topic::Clock => "clock",
        }
    }
}

fn all_topics() -> Vec<Topic> {
    <Topic as strum::VariantArray>::VARIANTS.to_vec()
}

/// The `[ros2]` table. Its presence (or the server's `--ros2` flag) turns the bridge on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ros2Config {
    /// ROS_DOMAIN_ID: the first chunk of every data key and token.
    pub domain_id: u32,
    /// Each robot's namespace; `{id}` is the robot id as a ROS name token (characters
    /// outside `[A-Za-z0-9_]` become `_`, a leading digit gets a `_`).
    pub namespace: String,
    /// The node name of each robot (in its namespace).
    pub node: String,
    /// Which robots become nodes: an id or a pattern with `*`.
    pub robots: String,
    pub topics: Vec<Topic>,
    pub distro: Distro,
    /// The frame of `ground_truth` poses (and of the world that `<ns>/odom` coincides with).
    pub world_frame: String,
    /// The type each robot's `cmd_vel` subscription announces: `twist`
    /// (geometry_msgs/msg/Twist, Jazzy's teleop and Nav2) or `twist_stamped` (Kilted's
    /// Nav2). Both are taken either way; the graph shows one, as ROS tools want one type
    /// per topic.
    pub cmd_vel_type: CmdVelType,
}

/// The message type a `cmd_vel` subscription announces.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CmdVelType {
    #[default]
    Twist,
    TwistStamped,
}

impl CmdVelType {
    pub fn msg_type(self) -> crate::MsgType {
        match self {
            CmdVelType::Twist => crate::MsgType::Twist,
            CmdVelType::TwistStamped => crate::MsgType::TwistStamped,
        }
    }
}

impl Default for Ros2Config {
    fn default() -> Self {
        Ros2Config {
            domain_id: 0,
            namespace: "/{id}".into(),
            node: "fleetsim".into(),
            robots: "*".into(),
            topics: all_topics(),
            distro: Distro::Jazzy,
            world_frame: "world".into(),
            cmd_vel_type: CmdVelType::Twist,
        }
    }
}

fn bad(field: &str, message: String) -> ProtoError {
    ProtoError::new(ErrorCode::OutOfRange, message).at(field)
}

impl Ros2Config {
    pub fn validate(&self) -> Result<(), ProtoError> {
        if self.domain_id > MAX_DOMAIN_ID {
            return Err(bad(
                "ros2.domain_id",
                format!("must be 0 to {MAX_DOMAIN_ID}, not {}", self.domain_id),
            ));
        }
        if !self.namespace.contains("{id}") {
            return Err(bad(
                "ros2.namespace",
                format!("{:?} must contain {{id}}", self.namespace),
            ));
        }
        let sample = self.namespace_of("robot");
        if !valid_namespace(&sample) {
            return Err(bad(
                "ros2.namespace",
                format!(
                    "{:?} is not an absolute ROS namespace (\"/\"-separated names of \
                     [A-Za-z0-9_], each not starting with a digit)",
                    self.namespace
                ),
            ));
        }
        if !valid_token(&self.node) {
            return Err(bad(
                "ros2.node",
                format!(
                    "{:?} is not a ROS node name ([A-Za-z_][A-Za-z0-9_]*)",
                    self.node
                ),
            ));
        }
        if !valid_token(&self.world_frame) {
            return Err(bad(
                "ros2.world_frame",
                format!(
                    "{:?} is not a frame name ([A-Za-z_][A-Za-z0-9_]*)",
                    self.world_frame
                ),
            ));
        }
        fleetsim_proto::keys::validate_pattern(&self.robots).map_err(|e| e.at("ros2.robots"))
    }

    /// Robot `id`'s namespace.
    pub fn namespace_of(&self, id: &str) -> String {
        self.namespace.replace("{id}", &crate::graph::ros_token(id))
    }

    pub fn has(&self, topic: Topic) -> bool {
        self.topics.contains(&topic)
    }
}
