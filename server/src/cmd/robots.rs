//! `robots`: specs and states, filtered by id globs and drive types.

use crate::server::Server;
use fleetsim_proto::codec;
use fleetsim_proto::control::{RobotFilter, RobotInfo, RobotsReply};
use fleetsim_proto::ProtoError;

impl Server {
    pub(crate) fn robots(&self, params: &[(String, String)]) -> Result<Vec<u8>, ProtoError> {
        let filter = RobotFilter::parse(params.iter().map(|(k, v)| (k.as_str(), v.as_str())))?;
        let robots = self
            .world
            .specs_where(|id, drive| filter.matches(id, drive))
            .into_iter()
            .map(|(spec, state)| {
                let twist_max = fleetsim_sim::Model::new(&spec.drive)
                    .ok()
                    .map(|m| m.twist_bounds());
                RobotInfo {
                    spec,
                    state,
                    twist_max,
                }
            })
            .collect();
        Ok(codec::encode(&RobotsReply {
            server: self.cfg.server.clone(),
            robots,
        }))
    }
}
