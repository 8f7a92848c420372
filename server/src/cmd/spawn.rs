//! `spawn`: robots from specs, on the server that should host them.

use crate::net::Reply;
use crate::routing::Refusal;
use crate::server::Server;
use fleetsim_proto::codec;
use fleetsim_proto::control::{EventKind, SpawnReply};
use fleetsim_proto::keys::Verb;
use fleetsim_proto::limits::{echo, echo_ids};
use fleetsim_proto::{ErrorCode, ProtoError, RobotSpec};

impl Server {
    pub(crate) fn spawn(&mut self, specs: Vec<RobotSpec>, explicit: bool, reply: Reply) {
        let answers = explicit || self.is_default();
        match self.spawn_mine(specs, explicit) {
            Ok(Some(ids)) if !ids.is_empty() => {
                let bytes = codec::encode(&SpawnReply {
                    server: self.cfg.server.clone(),
                    spawned: ids.clone(),
                });
                self.event_about(EventKind::Spawned, "spawned", ids.clone());
                // The reply goes out after the roster change, so that other servers
                // know the new robots before the client does.
                self.roster_changed(ids, Vec::new(), Some((reply, bytes)));
            }
            Ok(Some(_)) => reply.send(Ok(codec::encode(&SpawnReply {
                server: self.cfg.server.clone(),
                spawned: Vec::new(),
            }))),
            Ok(None) => {}
            Err(e) => self.answer(Verb::Spawn, answers, Err(e), reply),
        }
    }

    /// `Ok(None)`: nothing in the request for this server; `Ok(Some(ids))`: spawned.
    pub(crate) fn spawn_mine(
        &mut self,
        specs: Vec<RobotSpec>,
        explicit: bool,
    ) -> Result<Option<Vec<String>>, Refusal> {
        let takes_unassigned = explicit || self.is_default();
        if specs.is_empty() && takes_unassigned {
            return Ok(Some(Vec::new()));
        }
        // An id twice in the request is refused by every server alike, wherever the two
        // specs would go (each server alone would see one of them).
        let mut seen = std::collections::HashSet::with_capacity(specs.len());
        if let Some((i, s)) = specs
            .iter()
            .enumerate()
            .find(|(_, s)| !seen.insert(s.id.as_str()))
        {
            return Err(Refusal::from(ProtoError::new(
                ErrorCode::DuplicateId,
                format!(
                    "robot {i} ({:?}): a robot with id {:?} already exists (an earlier spec of this request)",
                    echo(&s.id),
                    echo(&s.id)
                ),
            )));
        }
        // This server's specs, with their places in the request (errors name those).
        let mut mine = Vec::new();
        let mut places = Vec::new();
        {
            let m = self.net.membership();
            for (i, s) in specs.into_iter().enumerate() {
                let place = mine.len();
                match s.server.as_deref() {
                    Some(srv) if srv == self.cfg.server => mine.push(s),
                    None if takes_unassigned => mine.push(s),
                    None => {}
                    // Another server's robot: its server answers for it, unless it does
                    // not exist or the request was addressed to this server.
                    Some(srv) if explicit || !m.servers().contains(&srv) => {
                        let why = if m.servers().contains(&srv) {
                            format!(
                                ", but this request was addressed to server {:?} (send it to `spawn/{}` or `spawn/*`)",
                                self.cfg.server,
                                echo(srv)
                            )
                        } else {
                            format!(", which is not serving world {:?}", self.cfg.name)
                        };
                        return Err(Refusal::from(ProtoError::new(
                            ErrorCode::UnknownServer,
                            format!(
                                "robot {:?} names server {:?}{why} (servers: {})",
                                s.id,
                                echo(srv),
                                echo_ids(&m.servers())
                            ),
                        )));
                    }
                    Some(_) => {}
                }
                if mine.len() > place {
                    places.push(i);
                }
            }
            if mine.is_empty() {
                return Ok(None);
            }
            // From here on the specs are this server's: it answers for them.
            if let Some(dup) = mine.iter().find(|s| m.elsewhere(&s.id)) {
                return Err(Refusal::owned(ProtoError::new(
                    ErrorCode::DuplicateId,
                    format!(
                        "a robot with id {:?} already exists on another server",
                        dup.id
                    ),
                )));
            }
        }
        // Named as the world's own checks name a spec: its place and its id.
        self.check_sensor_rates(&mine).map_err(|(k, e)| {
            Refusal::owned(e.at(format!("robot {} ({:?})", places[k], echo(&mine[k].id))))
        })?;
        // Other servers' robots where their latest frames show them, not where this
        // server's last step saw them (in lockstep that step may be long past).
        self.update_foreign();
        let stamp = self.stamp();
        let handles = self
            .world
            .spawn_from(mine, &places, self.cfg.command_timeout, stamp)
            .map_err(Refusal::owned)?;
        Ok(Some(
            handles
                .iter()
                .filter_map(|h| self.world.id(*h).map(String::from))
                .collect(),
        ))
    }
}
