//! One file per request verb, as the Zenoh layer hands them over ([`Request`]: the verb,
//! whether it was addressed to this server, the decoded body and a reply handle).
//!
//! - `spawn`, `despawn`, `robots`, `control` (with the lockstep `step`), `stats`,
//!   `roster`: the queryable verbs of PROTOCOL.md.
//! - `commands`: the `robot/<id>/cmd` puts, refused puts and controllers gone.

mod commands;
mod control;
mod despawn;
mod robots;
mod roster;
mod spawn;
mod stats;

/// A handler's answer: a reply, nothing (the request is not for this server), or a
/// refusal.
pub(crate) type Handled = Result<Option<Vec<u8>>, Refusal>;

use crate::net::{Body, Request};
use crate::routing::Refusal;
use crate::server::Server;
use fleetsim_proto::codec;
use std::time::Instant;

impl Server {
    pub(crate) fn request(&mut self, req: Request) {
        if !req.rechecked && self.names_unknown(&req) {
            self.net.recheck(req);
            return;
        }
        let Request {
            verb,
            addressed,
            body,
            reply,
            fingerprint,
            ..
        } = req;
        self.serving = fingerprint;
        let began = Instant::now();
        let _took = scopeguard(move || {
            tracing::debug!(
                verb = verb.as_str(),
                took_ms = began.elapsed().as_secs_f64() * 1e3,
                "request"
            )
        });
        // Errors about the request itself are answered by the server it was addressed
        // to, or by the default server for a wildcard query, so a client gets one.
        let answers = addressed || self.is_default();
        let result: Handled = match body {
            Err(e) => Err(Refusal::from(e)),
            Ok(Body::Spawn(specs)) => return self.spawn(specs, addressed, reply),
            Ok(Body::Despawn(req)) => return self.despawn(req, addressed, reply),
            // Made on the reply's thread.
            Ok(Body::Robots(params)) => match self.robots(&params) {
                Ok(make) => return reply.send_with(make),
                Err(e) => Err(Refusal::from(e)),
            },
            Ok(Body::Step(steps, commands)) => {
                // A binary step: the reply is the frame in the world's frame encoding.
                let encoding = self.cfg.frame_encoding;
                match self.lockstep_batch(steps, commands, encoding) {
                    Ok(bytes) => {
                        return reply.send_as(Ok(bytes), Some(encoding.zenoh_encoding()));
                    }
                    Err(e) => Err(e),
                }
            }
            Ok(Body::Control(req)) => {
                // Addressed to this server, a step steps only its robots: a command for
                // another's would be dropped without a word.
                let named = match &req {
                    fleetsim_proto::control::ControlRequest::Step { commands, .. } if addressed => {
                        self.only_mine(commands.keys(), "control")
                    }
                    _ => Ok(()),
                };
                named.and_then(|()| self.control(req))
            }
            Ok(Body::Stats) => Ok(Some(codec::encode(&self.stats()))),
            Ok(Body::Roster) => Ok(Some(self.roster())),
            Ok(Body::Map) => {
                let map = self.map();
                return reply.send_with(move || codec::encode(&map));
            }
        };
        self.answer(verb, answers, result, reply);
    }

    /// For a request addressed to this server: each robot it names is this server's,
    /// else it is refused whole (`unknown_robot`), naming the first that is not.
    pub(crate) fn only_mine<'a>(
        &self,
        ids: impl IntoIterator<Item = &'a String>,
        verb: &str,
    ) -> Result<(), Refusal> {
        match ids.into_iter().find(|id| !self.world.contains(id)) {
            None => Ok(()),
            Some(other) => Err(Refusal::from(fleetsim_proto::ProtoError::new(
                fleetsim_proto::ErrorCode::UnknownRobot,
                format!(
                    "robot {:?} is not server {:?}'s, and this request was addressed to it \
                     (send it to `{verb}/*`, or to the robot's server)",
                    fleetsim_proto::limits::echo(other),
                    self.cfg.server
                ),
            ))),
        }
    }
}

/// Run `f` when the returned value is dropped.
fn scopeguard(f: impl FnOnce()) -> impl Drop {
    struct Guard<F: FnOnce()>(Option<F>);
    impl<F: FnOnce()> Drop for Guard<F> {
        fn drop(&mut self) {
            if let Some(f) = self.0.take() {
                f();
            }
        }
    }
    Guard(Some(f))
}
