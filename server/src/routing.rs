//! Routing in a world of several servers: which server answers for a robot or a
//! request, and whether a named robot is unknown (checked again against fresh rosters).

use crate::cmd::Handled;
use crate::membership::Membership;
use crate::net::{Body, Reply, Request};
use crate::server::Server;
use fleetsim_proto::control::ControlRequest;
use fleetsim_proto::keys::Verb;
use fleetsim_proto::limits::{echo, echo_ids};
use fleetsim_proto::{ErrorCode, ProtoError};
use std::time::Instant;

impl Server {
    /// The world's default server: the alive server with the smallest id. It answers
    /// for robots no server owns and takes spawns that name no server.
    pub(crate) fn is_default(&self) -> bool {
        self.net.membership().is_default()
    }

    /// Whether this server answers for robot `id`: it owns it, or nobody does and this
    /// is the default server.
    pub(crate) fn responsible(&self, id: &str) -> bool {
        if self.world.contains(id) {
            return true;
        }
        let m = self.net.membership();
        !m.elsewhere(id) && m.is_default()
    }

    /// Whether `req` names a robot that exists nowhere this server knows of, in a world
    /// of several servers, or is a spawn while a `server/<id>` token has sent no roster
    /// yet: then it is checked again against fresh rosters ([`Net::recheck`]).
    pub(crate) fn names_unknown(&self, req: &Request) -> bool {
        // A spawn waits for the roster of a token just seen, so that neither a new
        // server nor a stray token splits or swallows the default.
        if let Ok(Body::Spawn(_)) = &req.body {
            return self.net.membership().pending();
        }
        let m = self.net.membership();
        // Alone, a server has no fresher rosters to look in: the ids are not gathered.
        if m.servers().len() <= 1 {
            return false;
        }
        let ids: Vec<&String> = match &req.body {
            Ok(Body::Despawn(d)) => d.ids.iter().collect(),
            Ok(Body::Control(ControlRequest::Step {
                commands, scans, ..
            })) => commands
                .keys()
                .chain(scans.iter().filter(|p| !p.contains('*')))
                .collect(),
            Ok(Body::Control(ControlRequest::ResetOdometry { ids, .. })) => ids.iter().collect(),
            Ok(Body::Step(_, c)) => c.iter().map(|(id, _)| id).collect(),
            _ => return false,
        };
        // Removed here a moment ago counts too: another server may host it since (a
        // robot moved), and its roster change may not have arrived yet.
        let now = Instant::now();
        ids.into_iter()
            .any(|id| self.unknown(&m, id, now, &req.fingerprint).is_some())
    }

    /// Whether robot `id` is unknown for the checks at `now` of the request of
    /// fingerprint `request`, and how: a robot this server removed a moment ago (and no
    /// other server hosts since), or one no server has (nor had a moment ago, removed by
    /// this same request's part at another server).
    pub(crate) fn unknown(
        &self,
        m: &Membership,
        id: &str,
        now: Instant,
        request: &str,
    ) -> Option<Refused> {
        if self.world.contains(id) || m.elsewhere(id) {
            return None;
        }
        match m.removed_elsewhere(id, now) {
            // This request's part at another server removed it: it exists for the
            // request (even if this server removed it too, earlier, before it moved).
            Some(Some(cause)) if cause == request => None,
            _ if m.was_mine(id, now) => Some(Refused::RemovedHere),
            Some(None) => None,
            _ => Some(Refused::Nowhere),
        }
    }

    /// Every id must exist on some server of the world (or have left it a moment ago,
    /// removed by the request being served, see [`crate::membership`]); else the whole
    /// request fails on every server alike.
    /// The refusal is this server's own (always answered) if it removed one of the
    /// unknown robots itself a moment ago.
    pub(crate) fn check_known<'a, I>(&self, ids: I) -> Result<(), Refusal>
    where
        I: IntoIterator<Item = &'a String>,
    {
        let now = Instant::now();
        let m = self.net.membership();
        let mut owned = false;
        let unknown: Vec<&String> = ids
            .into_iter()
            .filter(|id| match self.unknown(&m, id, now, &self.serving) {
                Some(how) => {
                    owned |= how == Refused::RemovedHere;
                    true
                }
                None => false,
            })
            .collect();
        if unknown.is_empty() {
            return Ok(());
        }
        let error = ProtoError::new(
            ErrorCode::UnknownRobot,
            format!(
                "no robot {} in world {:?}",
                echo_ids(&unknown),
                self.cfg.name
            ),
        );
        Err(Refusal { error, owned })
    }

    pub(crate) fn answer(&mut self, verb: Verb, answers: bool, result: Handled, reply: Reply) {
        match result {
            Ok(Some(bytes)) => reply.send(Ok(bytes)),
            Ok(None) => {}
            Err(Refusal { error: e, owned }) => {
                if answers || owned {
                    self.count(&e);
                    tracing::debug!(verb = verb.as_str(), code = %e.code, "{}", echo(&e.message));
                    reply.send(Err(e));
                }
            }
        }
    }
}

/// Why a named robot is unknown ([`Server::unknown`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Refused {
    /// This server removed it a moment ago: it answers for it.
    RemovedHere,
    /// No server has it, nor had it a moment ago.
    Nowhere,
}

/// A refused request. Errors about the request as a whole are answered only by the
/// server it was addressed to or the default server (so a client gets one answer);
/// errors about robots this server took on (`owned`) are always answered.
#[derive(Debug)]
pub(crate) struct Refusal {
    pub(crate) error: ProtoError,
    pub(crate) owned: bool,
}

impl Refusal {
    pub(crate) fn owned(error: ProtoError) -> Self {
        Refusal { error, owned: true }
    }
}

impl From<ProtoError> for Refusal {
    fn from(error: ProtoError) -> Self {
        Refusal {
            error,
            owned: false,
        }
    }
}
