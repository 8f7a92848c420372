//! `robots`: specs and states, filtered by id globs and drive types.

#[allow(unused_imports)] // the doc link
use crate::net::Reply;
use crate::server::Server;
use fleetsim_proto::codec;
use fleetsim_proto::control::{RobotFilter, RobotInfo, RobotsReply};
use fleetsim_proto::ProtoError;

impl Server {
    /// The matching robots' specs and states, taken now, and the reply's making: their
    /// twist boxes and the encoding, for the reply's own thread ([`Reply::send_with`];
    /// 100k robots are tens of MB of JSON).
    pub(crate) fn robots(
        &self,
        params: &[(String, String)],
    ) -> Result<impl FnOnce() -> Vec<u8> + Send + 'static, ProtoError> {
        let filter = RobotFilter::parse(params.iter().map(|(k, v)| (k.as_str(), v.as_str())))?;
        let robots = self
            .world
            .specs_where(|id, drive| filter.matches(id, drive));
        let server = self.cfg.server.clone();
        let mut held = self.net.controller_tags();
        Ok(move || {
            let robots = robots
                .into_iter()
                .map(|(spec, state)| {
                    let twist_max = fleetsim_sim::Model::new(&spec.drive)
                        .ok()
                        .map(|m| m.twist_bounds());
                    let controllers = held.remove(&spec.id).unwrap_or_default();
                    RobotInfo {
                        spec,
                        state,
                        twist_max,
                        controllers,
                    }
                })
                .collect();
            codec::encode(&RobotsReply { server, robots })
        })
    }
}
