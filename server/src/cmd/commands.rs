//! `robot/<id>/cmd` puts: the newest command of each robot, refused puts and
//! controllers gone, applied once per loop turn.

use crate::net::Drained;
use crate::server::Server;
use fleetsim_proto::control::EventKind;
use fleetsim_proto::keys::RobotTopic;

impl Server {
    /// Apply what the callbacks left: the newest command of each robot, refused puts,
    /// controllers gone.
    pub(crate) fn drain(&mut self) {
        let Drained {
            commands,
            superseded,
            refused,
            refused_uncounted,
            controllers_gone,
        } = self.net.drain();
        let stamp = self.stamp();
        // Replaced before they were applied: checked all the same (against the robot as
        // it stands, as they would have been applied), so that a bad put is reported
        // whenever it arrived.
        for (id, cmd) in superseded {
            let refused = if self.world.contains(&id) {
                self.world.check_command(&id, &cmd).err()
            } else if self.responsible(&id) {
                Some(fleetsim_sim::world::unknown_robot(&id))
            } else {
                None
            };
            if let Some(e) = refused {
                let key = self.keys().robot(&id, RobotTopic::Cmd);
                self.reject(e, Some(id), Some(key));
            }
        }
        for (id, cmd) in commands {
            if self.world.contains(&id) {
                match self.world.command(&id, &cmd, stamp) {
                    Ok(()) => self.counters.commands += 1,
                    Err(e) => {
                        let key = self.keys().robot(&id, RobotTopic::Cmd);
                        self.reject(e, Some(id), Some(key));
                    }
                }
            } else if self.responsible(&id) {
                let e = fleetsim_sim::world::unknown_robot(&id);
                let key = self.keys().robot(&id, RobotTopic::Cmd);
                self.reject(e, Some(id), Some(key));
            }
        }
        for r in refused {
            let mine = match &r.robot {
                Some(id) => self.responsible(id),
                None => self.is_default(),
            };
            if mine {
                self.reject(r.error, r.robot, Some(r.key));
            }
        }
        if !refused_uncounted.is_empty() && self.is_default() {
            for (code, n) in refused_uncounted {
                *self.counters.errors.entry(code).or_default() += n;
                *self.errors.by_code.entry(code).or_default() += n;
                self.counters.refused += n;
                self.net.events_dropped(n);
            }
        }
        let mut stopped = Vec::new();
        // A robot whose tokens went several at once is stopped, and named, once.
        let mut seen = std::collections::HashSet::new();
        for id in controllers_gone {
            if seen.insert(id.clone()) && self.world.stop(&id) {
                stopped.push(id);
            }
        }
        if !stopped.is_empty() {
            self.event_about(
                EventKind::Stopped,
                "controller liveliness token disappeared",
                stopped,
            );
        }
    }
}
