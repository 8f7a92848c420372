//! `despawn`: remove robots by id, on the servers that host them.

use crate::net::Reply;
use crate::routing::Refusal;
use crate::server::Server;
use fleetsim_proto::codec;
use fleetsim_proto::control::{DespawnReply, DespawnRequest, EventKind};
use fleetsim_proto::keys::Verb;
use std::time::Instant;

impl Server {
    pub(crate) fn despawn(&mut self, req: DespawnRequest, explicit: bool, reply: Reply) {
        let answers = explicit || self.is_default();
        let result = self.despawn_mine(req, answers, explicit);
        match result {
            Ok(Some(mine)) if !mine.is_empty() => {
                let bytes = codec::encode(&DespawnReply {
                    server: self.cfg.server.clone(),
                    despawned: mine.clone(),
                });
                self.event_about(EventKind::Despawned, "despawned", mine.clone());
                self.roster_changed(Vec::new(), mine, Some((reply, bytes)));
            }
            Ok(Some(_)) => {
                let bytes = codec::encode(&DespawnReply {
                    server: self.cfg.server.clone(),
                    despawned: Vec::new(),
                });
                reply.send(Ok(bytes));
            }
            Ok(None) => {}
            Err(e) => self.answer(Verb::Despawn, answers, Err(e), reply),
        }
    }

    /// `Ok(None)`: nothing for this server; `Ok(Some(ids))`: removed (empty: an empty
    /// request, answered by the server that answers for the request). A request
    /// addressed to this server (`explicit`) that names another server's robot is
    /// refused whole, naming it.
    pub(crate) fn despawn_mine(
        &mut self,
        req: DespawnRequest,
        answers: bool,
        explicit: bool,
    ) -> Result<Option<Vec<String>>, Refusal> {
        if req.ids.is_empty() {
            return Ok(answers.then(Vec::new));
        }
        self.check_known(&req.ids)?;
        if explicit {
            self.only_mine(&req.ids, "despawn")?;
        }
        let mine: Vec<String> = req
            .ids
            .into_iter()
            .filter(|id| self.world.contains(id))
            .collect();
        if mine.is_empty() {
            return Ok(None);
        }
        let now = Instant::now();
        for id in &mine {
            self.world.despawn(id);
            self.net.membership().removed_here(id, now);
        }
        Ok(Some(mine))
    }
}
