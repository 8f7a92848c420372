//! rmw_zenoh's graph and data formats: data key expressions, liveliness tokens with
//! their QoS field, publisher GIDs and the attachment every sample carries.
//!
//! Written from rmw_zenoh's design document and `rmw_zenoh_cpp/src/detail/`
//! (`liveliness_utils.cpp`, `attachment_helpers.cpp`, `qos.cpp`); PROTOCOL.md §11
//! restates each format with an example.

use crate::msg::MsgType;
use crate::Distro;

/// First chunk of every graph token.
pub const ADMIN_SPACE: &str = "@ros2_lv";

/// What a liveliness token announces.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EntityKind {
    Node,
    Publisher,
    Subscription,
}

impl EntityKind {
    pub fn code(self) -> &'static str {
        match self {
            EntityKind::Node => "NN",
            EntityKind::Publisher => "MP",
            EntityKind::Subscription => "MS",
        }
    }
}

/// The QoS every fleetsim endpoint announces: reliable, volatile, keep last 10, no
/// deadline, lifespan or liveliness lease (`:2:,10:,:,:,,`). Durability is written out
/// (2 = volatile), as an empty field meant transient local to older Jazzy builds.
pub const QOS: &str = ":2:,10:,:,:,,";

/// A name with every `/` replaced by `%`, as tokens carry names (`/` → `%`).
pub fn mangle(name: &str) -> String {
    name.replace('/', "%")
}

/// The data key of `topic` (an absolute ROS name) carrying `ty`:
/// `<domain>/<topic without its leading '/'>/<dds type>/<hash>`.
pub fn data_key(domain: u32, topic: &str, ty: MsgType, distro: Distro) -> String {
    format!(
        "{domain}/{}/{}/{}",
        topic.trim_matches('/'),
        ty.dds_name(),
        distro.type_hash(ty)
    )
}

/// A node's place in the graph.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeName {
    pub domain: u32,
    /// The session's Zenoh id, as `ZenohId`'s Display prints it.
    pub zid: String,
    /// The node's id (from the same per-session counter as every entity's).
    pub nid: u64,
    /// Absolute namespace, `/` for the root.
    pub namespace: String,
    pub name: String,
}

impl NodeName {
    /// The full name, as `ros2 node list` prints it.
    pub fn fqn(&self) -> String {
        if self.namespace == "/" {
            format!("/{}", self.name)
        } else {
            format!("{}/{}", self.namespace, self.name)
        }
    }

    /// `@ros2_lv/<domain>/<zid>/<nid>/<eid>/<kind>/<enclave>/<namespace>/<node>`.
    fn token_prefix(&self, eid: u64, kind: EntityKind) -> String {
        format!(
            "{ADMIN_SPACE}/{}/{}/{}/{eid}/{}/%/{}/{}",
            self.domain,
            self.zid,
            self.nid,
            kind.code(),
            mangle(&self.namespace),
            mangle(&self.name)
        )
    }

    /// The node's own token (`NN`, eid = nid).
    pub fn node_token(&self) -> String {
        self.token_prefix(self.nid, EntityKind::Node)
    }

    /// The token of endpoint `eid` of this node on `topic` with `ty`:
    /// `…/<mangled topic>/<dds type>/<hash>/<qos>`.
    pub fn endpoint_token(
        &self,
        eid: u64,
        kind: EntityKind,
        topic: &str,
        ty: MsgType,
        distro: Distro,
    ) -> String {
        format!(
            "{}/{}/{}/{}/{QOS}",
            self.token_prefix(eid, kind),
            mangle(topic),
            ty.dds_name(),
            distro.type_hash(ty)
        )
    }
}

/// A publisher's GID: XXH3-128 (seed 0) of its liveliness token's key, low 64 bits then
/// high 64 bits, each little endian.
pub fn gid(token: &str) -> [u8; 16] {
    xxhash_rust::xxh3::xxh3_128(token.as_bytes()).to_le_bytes()
}

/// Bytes of [`Attachment`] on the wire.
pub const ATTACHMENT_BYTES: usize = 33;

/// What rmw_zenoh attaches to every sample (zenoh-ext serialization): the publisher's
/// sequence number (from 1), the source timestamp (ns since the Unix epoch, wall
/// clock) and the publisher's GID.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Attachment {
    pub sequence_number: i64,
    pub source_timestamp: i64,
    pub gid: [u8; 16],
}

impl Attachment {
    /// `seq i64 LE | ts i64 LE | 0x10 (the array's VarInt length) | gid[16]`.
    pub fn encode(&self) -> [u8; ATTACHMENT_BYTES] {
        let mut out = [0u8; ATTACHMENT_BYTES];
        out[..8].copy_from_slice(&self.sequence_number.to_le_bytes());
        out[8..16].copy_from_slice(&self.source_timestamp.to_le_bytes());
        out[16] = 16;
        out[17..].copy_from_slice(&self.gid);
        out
    }

    pub fn decode(bytes: &[u8]) -> Option<Attachment> {
        if bytes.len() != ATTACHMENT_BYTES || bytes[16] != 16 {
            return None;
        }
        let mut seq = [0u8; 8];
        let mut ts = [0u8; 8];
        let mut gid = [0u8; 16];
        seq.copy_from_slice(&bytes[..8]);
        ts.copy_from_slice(&bytes[8..16]);
        gid.copy_from_slice(&bytes[17..]);
        Some(Attachment {
            sequence_number: i64::from_le_bytes(seq),
            source_timestamp: i64::from_le_bytes(ts),
            gid,
        })
    }
}

/// Whether `name` is one valid ROS name token: `[A-Za-z_][A-Za-z0-9_]*`.
pub fn valid_token(name: &str) -> bool {
    let mut b = name.bytes();
    b.next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == b'_')
        && b.all(|c| c.is_ascii_alphanumeric() || c == b'_')
}

/// Whether `ns` is an absolute ROS namespace: `/`, or `/`-separated valid tokens after
/// a leading `/`.
pub fn valid_namespace(ns: &str) -> bool {
    ns == "/"
        || ns
            .strip_prefix('/')
            .is_some_and(|rest| rest.split('/').all(valid_token))
}

/// A robot id as one ROS name token: each character outside `[A-Za-z0-9_]` becomes
/// `_`, and a leading digit gets a `_` in front.
pub fn ros_token(id: &str) -> String {
    let mut s: String = id
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    if s.starts_with(|c: char| c.is_ascii_digit()) || s.is_empty() {
        s.insert(0, '_');
    }
    s
}
