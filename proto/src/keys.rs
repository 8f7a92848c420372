//! Every key expression of the protocol, built and parsed here and nowhere else.
//!
//! All keys live under `fleetsim/<world>/`. Per-server keys end in the server id so that
//! several servers can serve one world: a wildcard (`*`) in that place reaches them all.

use crate::spec::validate_id;
use crate::ProtoError;

/// First chunk of every key.
pub const ROOT: &str = "fleetsim";

/// The queryables every server declares, each at `fleetsim/<world>/<verb>/<server>`.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    strum::IntoStaticStr,
    strum::VariantArray,
    strum::Display,
    strum::EnumString,
)]
#[strum(serialize_all = "snake_case")]
pub enum Verb {
    Spawn,
    Despawn,
    Robots,
    Control,
    Stats,
    /// The ids a server hosts (`roster/<server>`); the same key carries its changes.
    Roster,
    /// The world's static geometry as this server has it (`map/<server>`).
    Map,
}

impl Verb {
    /// Every variant, in declaration order.
    pub const ALL: &'static [Verb] = <Verb as strum::VariantArray>::VARIANTS;

    /// The wire name.
    pub fn as_str(self) -> &'static str {
        self.into()
    }
}

/// The per-robot keys, at `fleetsim/<world>/robot/<id>/<topic>`.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    strum::IntoStaticStr,
    strum::VariantArray,
    strum::Display,
    strum::EnumString,
)]
#[strum(serialize_all = "snake_case")]
pub enum RobotTopic {
    /// Commands, put by clients.
    Cmd,
    /// Ground-truth state, put by the owning server.
    State,
    /// Odometry estimate, put by the owning server.
    Odom,
    /// Liveliness token of the owning server while the robot exists, with
    /// `robot_liveliness` on (off by default: servers learn robots from rosters).
    Alive,
    /// Liveliness token a client declares while it controls the robot.
    Controller,
}

impl RobotTopic {
    /// Every variant, in declaration order.
    pub const ALL: &'static [RobotTopic] = <RobotTopic as strum::VariantArray>::VARIANTS;

    /// The wire name.
    pub fn as_str(self) -> &'static str {
        self.into()
    }
}

/// Builds the keys of one world.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WorldKeys {
    prefix: String,
}

impl WorldKeys {
    /// Keys of world `world` (a valid id).
    pub fn new(world: &str) -> Result<Self, ProtoError> {
        validate_id(world).map_err(|e| e.at("world"))?;
        Ok(WorldKeys {
            prefix: format!("{ROOT}/{world}"),
        })
    }

    /// `fleetsim/<world>`.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// `fleetsim/<world>/robot/<id>/<topic>`; `id` may be `*`.
    pub fn robot(&self, id: &str, topic: RobotTopic) -> String {
        format!("{}/robot/{id}/{}", self.prefix, topic.as_str())
    }

    /// `fleetsim/<world>/robot/<id>/controller/<tag>`: the controller token a session
    /// declares, `tag` naming the session (its commands carry the tag as their
    /// attachment, see PROTOCOL.md).
    pub fn controller(&self, id: &str, tag: &str) -> String {
        format!("{}/{tag}", self.robot(id, RobotTopic::Controller))
    }

    /// `fleetsim/<world>/robot/*/controller/**`: every controller token, with a tag or
    /// without.
    pub fn all_controllers(&self) -> String {
        format!("{}/**", self.all_robots(RobotTopic::Controller))
    }

    /// `fleetsim/<world>/robot/*/<topic>`: that topic of every robot.
    pub fn all_robots(&self, topic: RobotTopic) -> String {
        self.robot("*", topic)
    }

    /// `fleetsim/<world>/robot/<id>/scan/<sensor>`; `id` and `sensor` may be `*`.
    /// `fleetsim/<world>/cmd_batch`: command batches for many robots (PROTOCOL.md,
    /// "Command batches"); every server applies the commands of its own robots.
    pub fn cmd_batch(&self) -> String {
        format!("{}/cmd_batch", self.prefix)
    }

    pub fn scan(&self, id: &str, sensor: &str) -> String {
        format!("{}/robot/{id}/scan/{sensor}", self.prefix)
    }

    /// `fleetsim/<world>/frame/<server>`; `server` may be `*`.
    pub fn frame(&self, server: &str) -> String {
        format!("{}/frame/{server}", self.prefix)
    }

    /// `fleetsim/<world>/events/<server>`; `server` may be `*`.
    pub fn events(&self, server: &str) -> String {
        format!("{}/events/{server}", self.prefix)
    }

    /// `fleetsim/<world>/server/<server>`: a server's liveliness token; `server` may be `*`.
    pub fn server(&self, server: &str) -> String {
        format!("{}/server/{server}", self.prefix)
    }

    /// `fleetsim/<world>/<verb>/<server>`; `server` may be `*` (every server).
    pub fn query(&self, verb: Verb, server: &str) -> String {
        format!("{}/{}/{server}", self.prefix, verb.as_str())
    }

    /// Parse a key of this world.
    pub fn parse<'k>(&self, key: &'k str) -> Option<Key<'k>> {
        let rest = key.strip_prefix(self.prefix.as_str())?.strip_prefix('/')?;
        let parts: Vec<&str> = rest.split('/').collect();
        match parts.as_slice() {
            ["robot", id, "controller"] => {
                validate_id(id).ok()?;
                Some(Key::Controller { id, tag: None })
            }
            ["robot", id, "controller", tag] => {
                validate_id(id).ok()?;
                validate_id(tag).ok()?;
                Some(Key::Controller { id, tag: Some(tag) })
            }
            ["robot", id, "scan", sensor] => {
                validate_id(id).ok()?;
                validate_id(sensor).ok()?;
                Some(Key::Scan { id, sensor })
            }
            ["robot", id, topic] => {
                let topic: RobotTopic = topic.parse().ok()?;
                validate_id(id).ok()?;
                Some(Key::Robot { id, topic })
            }
            ["frame", s] => Some(Key::Frame { server: s }),
            ["events", s] => Some(Key::Events { server: s }),
            ["server", s] => Some(Key::Server { server: s }),
            [verb, s] => {
                let verb: Verb = verb.parse().ok()?;
                Some(Key::Query { verb, server: s })
            }
            _ => None,
        }
    }
}

/// A parsed key of one world.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Key<'k> {
    /// Any robot topic but the controller's.
    Robot {
        id: &'k str,
        topic: RobotTopic,
    },
    /// A controller token, `robot/<id>/controller` or `robot/<id>/controller/<tag>`.
    Controller {
        id: &'k str,
        tag: Option<&'k str>,
    },
    /// A sensor's scans, `robot/<id>/scan/<sensor>`.
    Scan {
        id: &'k str,
        sensor: &'k str,
    },
    Frame {
        server: &'k str,
    },
    Events {
        server: &'k str,
    },
    Server {
        server: &'k str,
    },
    Query {
        verb: Verb,
        server: &'k str,
    },
}

/// Check an id pattern: an id ([`validate_id`]) in which `*` may stand for any run of
/// characters.
pub fn validate_pattern(pattern: &str) -> Result<(), ProtoError> {
    if pattern == "*" {
        return Ok(());
    }
    let probe = pattern.replace('*', "x");
    validate_id(&probe).map_err(|_| {
        ProtoError::new(
            crate::ErrorCode::InvalidId,
            format!(
                "pattern {:?} must be 1 to 64 characters of [A-Za-z0-9_.-*]",
                crate::limits::echo(pattern)
            ),
        )
    })
}

/// Match an id against a pattern where `*` matches any run of characters (as in the
/// `robots` selector's `id=` filter and a key chunk wildcard). No allocation.
pub fn glob(pattern: &str, text: &str) -> bool {
    let mut parts = pattern.split('*');
    let first = parts.next().unwrap_or("");
    let Some(rest) = text.strip_prefix(first) else {
        return false;
    };
    let Some(last) = parts.next_back() else {
        // No `*`: the whole pattern.
        return rest.is_empty();
    };
    let Some(mut rest) = rest.strip_suffix(last) else {
        return false;
    };
    for mid in parts {
        match rest.find(mid) {
            Some(i) => rest = &rest[i + mid.len()..],
            None => return false,
        }
    }
    true
}

/// An id pattern (`*` for any run of characters, as [`glob`] reads it) as the Zenoh key
/// chunk that matches the same ids: `*` alone stays `*` (one whole chunk); inside a
/// chunk each run of `*` becomes Zenoh's sub-chunk wildcard `$*` (`car-*` → `car-$*`,
/// which Zenoh needs: a bare `*` may not share a chunk). A pattern already in Zenoh's
/// form (with a `$`), an id and the empty pattern (which Zenoh refuses) pass as they are.
pub fn key_chunk(pattern: &str) -> String {
    if !pattern.contains('*') || pattern.contains('$') {
        return pattern.to_string();
    }
    if pattern.chars().all(|c| c == '*') {
        return "*".to_string();
    }
    let mut out = String::with_capacity(pattern.len() + 4);
    let mut star = false;
    for c in pattern.chars() {
        if c == '*' {
            if !star {
                out.push_str("$*");
            }
            star = true;
        } else {
            out.push(c);
            star = false;
        }
    }
    out
}

/// Check the id patterns of one request, `field` naming them: each valid
/// ([`validate_pattern`]), at most [`crate::limits::IDS_PER_REQUEST`] of them and at
/// most [`crate::limits::ID_WILDCARDS`] with a `*`.
pub fn check_patterns<S: AsRef<str>>(field: &str, patterns: &[S]) -> Result<(), ProtoError> {
    crate::limits::count(field, patterns.len(), crate::limits::IDS_PER_REQUEST)?;
    let mut wild = 0;
    for p in patterns {
        validate_pattern(p.as_ref()).map_err(|e| e.at(field))?;
        wild += usize::from(p.as_ref().contains('*'));
    }
    if wild > crate::limits::ID_WILDCARDS {
        return Err(ProtoError::new(
            crate::ErrorCode::TooLarge,
            format!(
                "`{field}` has {wild} patterns with `*`; at most {} (name ids without `*` as many as you like)",
                crate::limits::ID_WILDCARDS
            ),
        ));
    }
    Ok(())
}

/// Checked id patterns ([`check_patterns`]), matched by a lookup for plain ids and
/// [`glob`] for the few with `*`.
#[derive(Debug, Clone, Default)]
pub struct IdPatterns {
    exact: std::collections::HashSet<String>,
    wild: Vec<String>,
}

impl IdPatterns {
    pub fn new(field: &str, patterns: Vec<String>) -> Result<IdPatterns, ProtoError> {
        check_patterns(field, &patterns)?;
        let (wild, exact): (Vec<String>, Vec<String>) =
            patterns.into_iter().partition(|p| p.contains('*'));
        Ok(IdPatterns {
            exact: exact.into_iter().collect(),
            wild,
        })
    }

    /// Whether no pattern was given.
    pub fn is_empty(&self) -> bool {
        self.exact.is_empty() && self.wild.is_empty()
    }

    /// Whether `id` matches some pattern.
    pub fn matches(&self, id: &str) -> bool {
        self.exact.contains(id) || self.wild.iter().any(|p| glob(p, id))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn globs() {
        assert!(glob("car-*", "car-01"));
        assert!(glob("*", "x"));
        assert!(glob("a*b*c", "aXbYc"));
        assert!(!glob("a*b*c", "aXcYb"));
        assert!(!glob("car", "car-01"));
        assert!(glob("ab*ab", "abab"));
        assert!(!glob("ab*ab", "aba"));
        assert!(glob("a*", "a") && glob("*a", "a") && glob("**", "") && glob("", ""));
        assert!(!glob("", "a") && !glob("a*b", "ab-") && glob("*-*-*", "a-b-c"));
    }

    #[test]
    fn id_patterns_become_zenoh_key_chunks() {
        assert_eq!(key_chunk("*"), "*");
        assert_eq!(key_chunk("**"), "*");
        assert_eq!(key_chunk("car-7"), "car-7");
        assert_eq!(key_chunk("car-*"), "car-$*");
        assert_eq!(key_chunk("*-1**x"), "$*-1$*x");
        assert_eq!(key_chunk("car-$*"), "car-$*");
        assert_eq!(key_chunk(""), "");
    }

    #[test]
    fn id_patterns_look_ids_up_and_bound_the_wildcards() {
        let ids = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let p = IdPatterns::new("id", ids(&["car-*", "omni1", "d2"])).expect("valid");
        assert!(p.matches("car-7") && p.matches("omni1") && p.matches("d2"));
        assert!(!p.matches("omni") && !p.matches("d") && !p.is_empty());
        assert!(IdPatterns::new("id", vec![]).expect("none").is_empty());
        let many: Vec<String> = (0..100_000).map(|i| format!("r{i}")).collect();
        assert!(IdPatterns::new("id", many)
            .expect("plain ids")
            .matches("r99999"));
        let wild: Vec<String> = (0..=crate::limits::ID_WILDCARDS)
            .map(|i| format!("*q{i}*"))
            .collect();
        let e = IdPatterns::new("id", wild).expect_err("too many wildcards");
        assert_eq!(e.code, crate::ErrorCode::TooLarge);
        let e = IdPatterns::new("id", ids(&["no space"])).expect_err("invalid");
        assert_eq!(e.code, crate::ErrorCode::InvalidId);
    }

    #[test]
    fn build_and_parse_round_trip() {
        let k = WorldKeys::new("demo").expect("valid world");
        for &topic in RobotTopic::ALL {
            let key = k.robot("r1", topic);
            let want = match topic {
                RobotTopic::Controller => Key::Controller {
                    id: "r1",
                    tag: None,
                },
                topic => Key::Robot { id: "r1", topic },
            };
            assert_eq!(k.parse(&key), Some(want));
        }
        assert_eq!(
            k.parse(&k.controller("r1", "0a1b")),
            Some(Key::Controller {
                id: "r1",
                tag: Some("0a1b")
            })
        );
        assert_eq!(k.parse("fleetsim/demo/robot/r1/controller/a/b"), None);
        for &verb in Verb::ALL {
            let key = k.query(verb, "s0");
            assert_eq!(k.parse(&key), Some(Key::Query { verb, server: "s0" }));
        }
        assert_eq!(k.parse(&k.frame("s0")), Some(Key::Frame { server: "s0" }));
        assert_eq!(k.parse("fleetsim/demo/robot/a/b/cmd"), None);
        assert_eq!(k.parse("fleetsim/other/robot/a/cmd"), None);
        assert_eq!(k.parse("fleetsim/demo/robot/a/nope"), None);
        assert!(WorldKeys::new("bad/world").is_err());
    }
}
