//! `robots`: specs and states, filtered by id globs and drive types.

use crate::server::Server;
use fleetsim_proto::codec;
use fleetsim_proto::control::{RobotInfo, RobotsReply};
use fleetsim_proto::keys::glob;
use fleetsim_proto::limits::echo;
use fleetsim_proto::{DriveKind, ErrorCode, ProtoError, RobotSpec};

impl Server {
    pub(crate) fn robots(&self, params: &[(String, String)]) -> Result<Vec<u8>, ProtoError> {
        let filter = Filter::parse(params.iter().map(|(k, v)| (k.as_str(), v.as_str())))?;
        let robots = self
            .world
            .specs()
            .into_iter()
            .filter(|s| filter.matches(s))
            .filter_map(|s| {
                let state = self.world.state(&s.id)?;
                let twist_max = fleetsim_sim::Model::new(&s.drive)
                    .ok()
                    .map(|m| m.twist_bounds());
                Some(RobotInfo {
                    spec: s,
                    state,
                    twist_max,
                })
            })
            .collect();
        Ok(codec::encode(&RobotsReply {
            server: self.cfg.server.clone(),
            robots,
        }))
    }
}

/// The `robots` selector's filter: `id` (comma-separated, `*` globs) and `drive`.
#[derive(Debug, Default)]
pub(crate) struct Filter {
    ids: Vec<String>,
    drives: Vec<DriveKind>,
}

impl Filter {
    pub(crate) fn parse<'a>(
        params: impl Iterator<Item = (&'a str, &'a str)>,
    ) -> Result<Filter, ProtoError> {
        let mut f = Filter::default();
        for (k, v) in params {
            match k {
                "id" => f
                    .ids
                    .extend(v.split(',').filter(|s| !s.is_empty()).map(String::from)),
                "drive" => {
                    for d in v.split(',').filter(|s| !s.is_empty()) {
                        f.drives.push(DriveKind::parse(d).ok_or_else(|| {
                            ProtoError::new(
                                ErrorCode::Schema,
                                format!("unknown drive type {:?}", echo(d)),
                            )
                        })?);
                    }
                }
                // Zenoh's own parameters start with an underscore.
                k if k.starts_with('_') => {}
                k => {
                    return Err(ProtoError::new(
                        ErrorCode::UnknownField,
                        format!(
                            "unknown selector parameter {:?} (use `id` and `drive`)",
                            echo(k)
                        ),
                    ))
                }
            }
        }
        Ok(f)
    }

    pub(crate) fn matches(&self, s: &RobotSpec) -> bool {
        (self.ids.is_empty() || self.ids.iter().any(|p| glob(p, &s.id)))
            && (self.drives.is_empty() || self.drives.contains(&s.drive.kind()))
    }
}
