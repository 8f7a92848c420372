//! Events and refusals: what the server publishes on `events/<server>`, and the counted,
//! rate-limited refusals of bad puts.

use crate::server::Server;
use fleetsim_proto::codec;
use fleetsim_proto::control::{Event, EventKind};
use fleetsim_proto::limits::echo;
use fleetsim_proto::limits::echo_ids;
use fleetsim_proto::ProtoError;

/// Error events (refused puts) published per second at most; the rest are counted.
pub const ERROR_EVENTS_PER_SECOND: u64 = 100;

/// Contact events published per second at most; every contact is counted in
/// `stats.contacts`.
pub const CONTACT_EVENTS_PER_SECOND: u64 = 100;

impl Server {
    pub(crate) fn event(&self, ev: Event) {
        self.net.event(codec::encode(&ev));
    }

    pub(crate) fn new_event(&self, kind: EventKind, message: String) -> Event {
        Event {
            server: self.cfg.server.clone(),
            time: self.world.time(),
            kind,
            code: None,
            message,
            robot: None,
            key: None,
            robots: Vec::new(),
            touching: Vec::new(),
        }
    }

    /// Contacts the last steps made ([`fleetsim_sim::World::take_contacts`]): counted
    /// in `stats.contacts`, each a `contact` event within [`CONTACT_EVENTS_PER_SECOND`].
    pub(crate) fn report_contacts(&mut self) {
        let (news, dropped) = self.world.take_contacts();
        let n = news.len() as u64 + dropped;
        if n == 0 {
            return;
        }
        self.counters.contacts += n;
        let now = std::time::Instant::now();
        if now.duration_since(self.contact_window.0) >= std::time::Duration::from_secs(1) {
            self.contact_window = (now, 0);
        }
        for c in news {
            if self.contact_window.1 >= CONTACT_EVENTS_PER_SECOND {
                self.net.events_dropped(1);
                continue;
            }
            self.contact_window.1 += 1;
            let mut ev = self.new_event(
                EventKind::Contact,
                format!("stopped at {}", echo_ids(&c.touching)),
            );
            // When it happened (a lockstep request of many steps publishes its contacts
            // at its end).
            ev.time = c.time;
            ev.robot = Some(c.robot);
            ev.touching = c.touching;
            self.event(ev);
        }
    }

    /// An event about some robots: one names its robot, more are counted.
    pub(crate) fn event_about(&self, kind: EventKind, why: &str, robots: Vec<String>) {
        let message = match robots.len() {
            1 => why.to_string(),
            n => format!("{why} ({n} robots)"),
        };
        let mut ev = self.new_event(kind, message);
        if robots.len() == 1 {
            ev.robot = robots.first().cloned();
        }
        ev.robots = robots;
        self.event(ev);
    }

    pub(crate) fn count(&mut self, e: &ProtoError) {
        *self.counters.errors.entry(e.code).or_default() += 1;
    }

    /// A refused put: counted, summarised in the log once a second, and reported on the
    /// events key within [`ERROR_EVENTS_PER_SECOND`].
    pub(crate) fn reject(&mut self, e: ProtoError, robot: Option<String>, key: Option<String>) {
        self.count(&e);
        self.counters.refused += 1;
        self.errors.roll(&self.cfg.server);
        *self.errors.by_code.entry(e.code).or_default() += 1;
        if !self.errors.admit() {
            self.net.events_dropped(1);
            return;
        }
        let mut ev = self.new_event(EventKind::Error, e.message);
        ev.code = Some(e.code);
        ev.robot = robot.map(|r| echo(&r));
        // Keys come cut already: a refused put's by `Net::refuse`, which keeps it (cutting
        // it again would count the bytes of the first cut's note), the others built here
        // from valid ids.
        ev.key = key;
        self.event(ev);
    }
}
