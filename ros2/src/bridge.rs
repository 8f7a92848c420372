//! The plan of the ROS 2 graph one server offers — a node per robot, a node per server —
//! and the samples of each publish tick: keys, CDR payloads and attachments, with each
//! publisher's own sequence numbers.

use crate::config::{Ros2Config, Topic};
use crate::graph::{data_key, gid, ros_token, Attachment, EntityKind, NodeName};
use crate::msg::{self, MsgType};
use fleetsim_proto::sensor::{LaserScan, SensorSpec};
use fleetsim_proto::{Command, ErrorCode, Frame, OdomState, ProtoError, RobotSpec};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// One sample to put: its data key, its CDR payload and its attachment.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    pub key: String,
    pub payload: Vec<u8>,
    pub attachment: [u8; crate::graph::ATTACHMENT_BYTES],
}

/// Namespace → robot id of every bridged robot: what a `cmd_vel` sample is routed by.
/// Shared between the [`Bridge`] (which keeps it) and the subscriber's callback.
pub type Routes = Arc<Mutex<HashMap<String, String>>>;

#[derive(Debug)]
struct Endpoint {
    key: String,
    gid: [u8; 16],
    seq: i64,
}

impl Endpoint {
    fn sample(&mut self, payload: Vec<u8>, wall_ns: i64) -> Sample {
        let attachment = Attachment {
            sequence_number: self.seq,
            source_timestamp: wall_ns,
            gid: self.gid,
        }
        .encode();
        self.seq += 1;
        Sample {
            key: self.key.clone(),
            payload,
            attachment,
        }
    }
}

#[derive(Debug)]
struct Lidar {
    sensor: String,
    frame: String,
    /// `base_link_from_sensor` (x, y, θ).
    mount: [f64; 3],
    endpoint: Option<Endpoint>,
}

#[derive(Debug)]
struct RobotNode {
    namespace: String,
    tokens: Vec<String>,
    odom_frame: String,
    base_frame: String,
    /// Whether `odom` carries the encoder estimate (the robot has `odometry`).
    encoders: bool,
    odom: Option<Endpoint>,
    truth: Option<Endpoint>,
    lidars: Vec<Lidar>,
}

/// The ROS 2 side of one server: who is a node, under which keys, with which counters.
#[derive(Debug)]
pub struct Bridge {
    cfg: Ros2Config,
    zid: String,
    next_id: u64,
    world_tokens: Vec<String>,
    tf: Option<Endpoint>,
    clock: Option<Endpoint>,
    robots: HashMap<String, RobotNode>,
    routes: Routes,
}

/// A frame name: a namespace's chunks without the leading `/` (tf2 refuses frame ids
/// that start with `/`), then `name`.
fn frame_in(namespace: &str, name: &str) -> String {
    let ns = namespace.trim_matches('/');
    if ns.is_empty() {
        name.to_string()
    } else {
        format!("{ns}/{name}")
    }
}

/// `ns` joined with a relative `name` into an absolute topic name.
fn topic_in(namespace: &str, name: &str) -> String {
    format!("{}/{name}", namespace.trim_end_matches('/'))
}

impl Bridge {
    /// The bridge of server `server`, whose Zenoh session has id `zid`.
    pub fn new(cfg: Ros2Config, zid: String, server: &str) -> Bridge {
        let mut b = Bridge {
            cfg,
            zid,
            next_id: 0,
            world_tokens: Vec::new(),
            tf: None,
            clock: None,
            robots: HashMap::new(),
            routes: Routes::default(),
        };
        let node = b.node("/", format!("fleetsim_{}", ros_token(server)));
        b.world_tokens.push(node.node_token());
        if b.cfg.has(Topic::Tf) {
            b.tf = Some(b.publisher(&node, "/tf", MsgType::TfMessage, None));
        }
        if b.cfg.has(Topic::Clock) {
            b.clock = Some(b.publisher(&node, "/clock", MsgType::Clock, None));
        }
        b
    }

    pub fn config(&self) -> &Ros2Config {
        &self.cfg
    }

    /// The routing table the `cmd_vel` callback reads.
    pub fn routes(&self) -> Routes {
        self.routes.clone()
    }

    /// The server node's tokens (its `NN` and its `/tf` and `/clock` publishers).
    pub fn world_tokens(&self) -> &[String] {
        &self.world_tokens
    }

    /// The key expressions to subscribe for every robot's `cmd_vel` (any namespace,
    /// any type hash, Twist and TwistStamped).
    pub fn cmd_vel_keys(&self) -> Vec<String> {
        [MsgType::Twist, MsgType::TwistStamped]
            .iter()
            .map(|t| format!("{}/**/cmd_vel/{}/*", self.cfg.domain_id, t.dds_name()))
            .collect()
    }

    fn node(&mut self, namespace: &str, name: String) -> NodeName {
        let nid = self.next_id;
        self.next_id += 1;
        NodeName {
            domain: self.cfg.domain_id,
            zid: self.zid.clone(),
            nid,
            namespace: namespace.to_string(),
            name,
        }
    }

    /// Declare one endpoint of `node`: its token goes to `tokens` (or the world's).
    fn endpoint_token(
        &mut self,
        node: &NodeName,
        kind: EntityKind,
        topic: &str,
        ty: MsgType,
        tokens: Option<&mut Vec<String>>,
    ) -> String {
        let eid = self.next_id;
        self.next_id += 1;
        let token = node.endpoint_token(eid, kind, topic, ty, self.cfg.distro);
        match tokens {
            Some(t) => t.push(token.clone()),
            None => self.world_tokens.push(token.clone()),
        }
        token
    }

    fn publisher(
        &mut self,
        node: &NodeName,
        topic: &str,
        ty: MsgType,
        tokens: Option<&mut Vec<String>>,
    ) -> Endpoint {
        let token = self.endpoint_token(node, EntityKind::Publisher, topic, ty, tokens);
        Endpoint {
            key: data_key(self.cfg.domain_id, topic, ty, self.cfg.distro),
            gid: gid(&token),
            seq: 1,
        }
    }

    /// Make robot `spec` a node if `robots` selects it: the tokens to declare for it.
    /// `None` when it is not selected, already bridged, or its namespace is taken by
    /// another robot (ids that differ only in characters a ROS name cannot hold).
    pub fn add(&mut self, spec: &RobotSpec) -> Option<Vec<String>> {
        if !fleetsim_proto::keys::glob(&self.cfg.robots, &spec.id)
            || self.robots.contains_key(&spec.id)
        {
            return None;
        }
        let namespace = self.cfg.namespace_of(&spec.id);
        {
            let mut routes = self.routes.lock().unwrap_or_else(|p| p.into_inner());
            if routes.contains_key(&namespace) {
                return None;
            }
            routes.insert(namespace.clone(), spec.id.clone());
        }
        let node = self.node(&namespace, self.cfg.node.clone());
        let mut tokens = vec![node.node_token()];
        let has = |t| self.cfg.has(t);
        let (odom_on, truth_on, scan_on, cmd_on) = (
            has(Topic::Odom),
            has(Topic::GroundTruth),
            has(Topic::Scan),
            has(Topic::CmdVel),
        );
        if cmd_on {
            let topic = topic_in(&namespace, "cmd_vel");
            self.endpoint_token(
                &node,
                EntityKind::Subscription,
                &topic,
                self.cfg.cmd_vel_type.msg_type(),
                Some(&mut tokens),
            );
        }
        let odom = odom_on.then(|| {
            let topic = topic_in(&namespace, "odom");
            self.publisher(&node, &topic, MsgType::Odometry, Some(&mut tokens))
        });
        let truth = truth_on.then(|| {
            let topic = topic_in(&namespace, "ground_truth");
            self.publisher(&node, &topic, MsgType::Odometry, Some(&mut tokens))
        });
        let mut lidars = Vec::new();
        for (i, SensorSpec::Lidar(l)) in spec.sensors.iter().enumerate() {
            let name = if i == 0 {
                "scan".to_string()
            } else {
                format!("scan_{}", ros_token(&l.id))
            };
            let endpoint = scan_on.then(|| {
                let topic = topic_in(&namespace, &name);
                self.publisher(&node, &topic, MsgType::LaserScan, Some(&mut tokens))
            });
            lidars.push(Lidar {
                sensor: l.id.clone(),
                frame: frame_in(&namespace, &ros_token(&l.id)),
                mount: l.pose,
                endpoint,
            });
        }
        self.robots.insert(
            spec.id.clone(),
            RobotNode {
                odom_frame: frame_in(&namespace, "odom"),
                base_frame: frame_in(&namespace, "base_link"),
                namespace,
                tokens: tokens.clone(),
                encoders: spec.odometry.is_some(),
                odom,
                truth,
                lidars,
            },
        );
        Some(tokens)
    }

    /// The data keys robot `id` publishes on (none if it is not bridged).
    pub fn data_keys(&self, id: &str) -> Vec<String> {
        let Some(n) = self.robots.get(id) else {
            return Vec::new();
        };
        n.odom
            .iter()
            .chain(&n.truth)
            .chain(n.lidars.iter().filter_map(|l| l.endpoint.as_ref()))
            .map(|e| e.key.clone())
            .collect()
    }

    /// Robot `id` is gone: the tokens to undeclare (none if it was not bridged).
    pub fn remove(&mut self, id: &str) -> Vec<String> {
        let Some(node) = self.robots.remove(id) else {
            return Vec::new();
        };
        self.routes
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .remove(&node.namespace);
        node.tokens
    }

    /// Bridged robots.
    pub fn len(&self) -> usize {
        self.robots.len()
    }

    pub fn is_empty(&self) -> bool {
        self.robots.is_empty()
    }

    /// Every sample of one publish tick: `odom`, `ground_truth` per robot, one `/tf`,
    /// each fresh scan, and `/clock`. `odometry` holds the encoder estimates (robots
    /// without one publish their ground truth on `odom`); `wall_ns` is the attachments'
    /// source timestamp.
    pub fn tick(
        &mut self,
        frame: &Frame,
        odometry: &[OdomState],
        scans: &[LaserScan],
        wall_ns: i64,
    ) -> Vec<Sample> {
        let estimates: HashMap<&str, &OdomState> =
            odometry.iter().map(|o| (o.id.as_str(), o)).collect();
        let mut out = Vec::with_capacity(2 * self.robots.len() + scans.len() + 2);
        let mut tf = msg::TfMessage::default();
        let world_frame = self.cfg.world_frame.clone();
        for s in &frame.robots {
            let Some(node) = self.robots.get_mut(&s.id) else {
                continue;
            };
            let stamp = msg::Time::from_secs(s.time);
            let twist = msg::Twist {
                linear: msg::Vector3 {
                    x: s.twist.vx,
                    y: s.twist.vy,
                    z: 0.0,
                },
                angular: msg::Vector3 {
                    x: 0.0,
                    y: 0.0,
                    z: s.twist.omega,
                },
            };
            let truth = msg::Pose::planar(s.pose.x, s.pose.y, s.pose.theta);
            let odom_pose = match estimates.get(s.id.as_str()) {
                Some(o) if node.encoders => msg::Pose::planar(o.pose.x, o.pose.y, o.pose.theta),
                _ => truth,
            };
            let odometry = |frame_id: &str, pose: msg::Pose| msg::Odometry {
                header: msg::Header {
                    stamp,
                    frame_id: frame_id.to_string(),
                },
                child_frame_id: node.base_frame.clone(),
                pose,
                pose_covariance: [0.0; 36],
                twist,
                twist_covariance: [0.0; 36],
            };
            let odom_msg = node
                .odom
                .is_some()
                .then(|| odometry(&node.odom_frame, odom_pose).encode());
            let truth_msg = node
                .truth
                .is_some()
                .then(|| odometry(&world_frame, truth).encode());
            if let (Some(e), Some(m)) = (node.odom.as_mut(), odom_msg) {
                out.push(e.sample(m, wall_ns));
            }
            if let (Some(e), Some(m)) = (node.truth.as_mut(), truth_msg) {
                out.push(e.sample(m, wall_ns));
            }
            if self.tf.is_some() {
                tf.transforms.push(msg::TransformStamped {
                    header: msg::Header {
                        stamp,
                        frame_id: node.odom_frame.clone(),
                    },
                    child_frame_id: node.base_frame.clone(),
                    transform: odom_pose,
                });
                for l in &node.lidars {
                    tf.transforms.push(msg::TransformStamped {
                        header: msg::Header {
                            stamp,
                            frame_id: node.base_frame.clone(),
                        },
                        child_frame_id: l.frame.clone(),
                        transform: msg::Pose::planar(l.mount[0], l.mount[1], l.mount[2]),
                    });
                }
            }
        }
        for scan in scans {
            let Some(node) = self.robots.get_mut(&scan.robot) else {
                continue;
            };
            let Some(l) = node.lidars.iter_mut().find(|l| l.sensor == scan.sensor) else {
                continue;
            };
            let Some(e) = l.endpoint.as_mut() else {
                continue;
            };
            let m = msg::LaserScan {
                header: msg::Header {
                    stamp: msg::Time::from_secs(scan.time),
                    frame_id: l.frame.clone(),
                },
                angle_min: scan.angle_min as f32,
                angle_max: scan.angle_max as f32,
                angle_increment: scan.angle_increment as f32,
                time_increment: scan.time_increment as f32,
                scan_time: scan.scan_time as f32,
                range_min: scan.range_min as f32,
                range_max: scan.range_max as f32,
                ranges: scan.ranges.clone(),
                intensities: scan.intensities.clone().unwrap_or_default(),
            };
            out.push(e.sample(m.encode(), wall_ns));
        }
        if let Some(e) = self.tf.as_mut() {
            if !tf.transforms.is_empty() {
                out.push(e.sample(tf.encode(), wall_ns));
            }
        }
        if let Some(e) = self.clock.as_mut() {
            let m = msg::Clock {
                clock: msg::Time::from_secs(frame.time),
            };
            out.push(e.sample(m.encode(), wall_ns));
        }
        out
    }
}

/// The namespace and message type of a `cmd_vel` data key of `domain`
/// (`<domain>/<ns>/cmd_vel/<type>/<hash>`).
pub fn parse_cmd_vel_key(domain: u32, key: &str) -> Option<(String, MsgType)> {
    let rest = key.strip_prefix(&format!("{domain}/"))?;
    let mut parts = rest.rsplitn(3, '/');
    let _hash = parts.next()?;
    let ty = match parts.next()? {
        t if t == MsgType::Twist.dds_name() => MsgType::Twist,
        t if t == MsgType::TwistStamped.dds_name() => MsgType::TwistStamped,
        _ => return None,
    };
    let ns = parts.next()?.strip_suffix("/cmd_vel")?;
    Some((format!("/{ns}"), ty))
}

/// A `cmd_vel` payload as fleetsim's universal `twist` command: v_x = linear.x,
/// v_y = linear.y, ω = angular.z (car-like drives by the bicycle convention: the
/// drive's inverse kinematics turns (v_x, ω) into a speed and a steering angle). The
/// other three components are ignored.
pub fn cmd_vel_command(ty: MsgType, payload: &[u8]) -> Result<Command, ProtoError> {
    if payload.len() > fleetsim_proto::limits::COMMAND_BYTES {
        return Err(ProtoError::new(
            ErrorCode::TooLarge,
            format!(
                "a cmd_vel of {} bytes; at most {} bytes",
                payload.len(),
                fleetsim_proto::limits::COMMAND_BYTES
            ),
        ));
    }
    let twist = match ty {
        MsgType::TwistStamped => msg::Twist::decode_stamped(payload),
        _ => msg::Twist::decode(payload),
    }
    .map_err(|e| {
        ProtoError::new(
            ErrorCode::Malformed,
            format!("cmd_vel is not a CDR {}: {e}", ty.ros_name()),
        )
    })?;
    let cmd = Command::Twist {
        vx: twist.linear.x,
        vy: twist.linear.y,
        omega: twist.angular.z,
    };
    cmd.validate()?;
    Ok(cmd)
}
