//! Who serves the world and which robots the other servers host (their `server/<id>`
//! tokens and `roster/<id>` rosters), with tombstones so that servers handling one
//! request agree while it removes robots.
//!
//! Every server of a world receives a wildcard request (`despawn/*`, a `step` on
//! `control/*`) at about the same time, and each removes or commands its own robots.
//! One server's part of the request (removing robot `a`) can reach another server, as
//! a roster change, *before* the request itself does; without tombstones that server
//! would then find `a` unknown and refuse its own part, and the request would be half
//! done. A robot removed less than [`TOMBSTONE`] ago therefore still counts as existing
//! for the checks of the request that removed it (the roster change carries that
//! request's fingerprint), and for no other: a later request naming it finds it gone
//! everywhere. A server also remembers the robots it removed itself for as long, so
//! that it, the robots' last owner, answers a request that names them again.
//!
//! A roster is of one run of its server (its `epoch`): a server restarted under the
//! same id counts its versions afresh, and its first change asks for its whole roster.
//!
//! A `server/<id>` token alone does not make a server: any session the ACL lets declare
//! one could, and a stray token with the smallest id would otherwise become the world's
//! default server and swallow every unassigned spawn. A token counts once its server's
//! roster has arrived; a token whose roster query got no answer is *silent* and left out
//! of the world until a roster from it arrives. A roster or a roster change from a
//! server without a live token is ignored.

use std::collections::{BTreeSet, HashMap, HashSet};
use std::time::{Duration, Instant};

/// How long a removed robot still counts as existing for a request's checks: far longer
/// than roster changes and queries take to cross any network a world runs on.
pub const TOMBSTONE: Duration = Duration::from_secs(10);

/// One other server's roster.
#[derive(Debug, Default)]
struct Hosted {
    /// The run of that server the roster is of (empty until one is heard of).
    epoch: String,
    version: u64,
    robots: HashSet<String>,
}

/// What a roster change asks of the caller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Applied {
    /// Applied (or an old change, ignored).
    Done,
    /// A change was missed: fetch the whole roster of that server.
    Fetch,
}

/// The world as this server sees it.
#[derive(Debug)]
pub struct Membership {
    me: String,
    /// Alive `server/<id>` tokens, this server's included.
    servers: BTreeSet<String>,
    /// Tokens whose roster query went unanswered.
    silent: HashSet<String>,
    /// The other servers' rosters.
    hosted: HashMap<String, Hosted>,
    /// Robot id → the other server that hosts it.
    owner: HashMap<String, String>,
    /// Robots of other servers removed, when, and by which request (its fingerprint,
    /// when the change said).
    gone: HashMap<String, (Instant, Option<String>)>,
    /// Robots this server removed, and when.
    removed_here: HashMap<String, Instant>,
}

impl Membership {
    pub fn new(me: &str) -> Self {
        Membership {
            me: me.to_string(),
            servers: BTreeSet::from([me.to_string()]),
            silent: HashSet::new(),
            hosted: HashMap::new(),
            owner: HashMap::new(),
            gone: HashMap::new(),
            removed_here: HashMap::new(),
        }
    }

    /// This server's id.
    pub fn me(&self) -> &str {
        &self.me
    }

    /// A server token appeared or disappeared (this server's own never leaves). A
    /// server that leaves takes its robots with it, at once (no request removed them,
    /// so no tombstones).
    pub fn server(&mut self, id: &str, alive: bool) {
        if alive {
            self.servers.insert(id.to_string());
        } else if id != self.me {
            self.servers.remove(id);
            self.silent.remove(id);
            if let Some(h) = self.hosted.remove(id) {
                for r in h.robots {
                    if self.owner.get(&r).is_some_and(|s| s == id) {
                        self.owner.remove(&r);
                    }
                }
            }
        }
    }

    /// Change `version` of run `epoch` of server `server`'s roster: `cause` the
    /// fingerprint of the request that removed `removed`.
    pub fn change(
        &mut self,
        server: &str,
        (epoch, version): (&str, u64),
        added: Vec<String>,
        removed: Vec<String>,
        cause: Option<String>,
        now: Instant,
    ) -> Applied {
        // A server without a live token is none: its changes would stand for ever (no
        // token leaves to take them away). Its roster is fetched once a token appears.
        if server == self.me || !self.servers.contains(server) {
            return Applied::Done;
        }
        let h = self.hosted.entry(server.to_string()).or_default();
        if h.epoch != epoch {
            // A server heard of for the first time, at its first change; or a server
            // restarted under the same id: its versions count afresh.
            if h.version == 0 && h.epoch.is_empty() && version == 1 {
                h.epoch = epoch.to_string();
            } else {
                return Applied::Fetch;
            }
        } else if version <= h.version {
            return Applied::Done;
        } else if version != h.version + 1 {
            return Applied::Fetch;
        }
        h.version = version;
        for id in &added {
            h.robots.insert(id.clone());
        }
        for id in &removed {
            h.robots.remove(id);
        }
        for id in added {
            self.gone.remove(&id);
            self.owner.insert(id, server.to_string());
        }
        self.remove(server, removed, now, cause);
        Applied::Done
    }

    /// The whole roster of run `epoch` of `server`, as of `version` (ignored if older
    /// than what is known of that run; a run other than the one known replaces it).
    pub fn roster(
        &mut self,
        server: &str,
        (epoch, version): (&str, u64),
        robots: Vec<String>,
        now: Instant,
    ) {
        if server == self.me || !self.servers.contains(server) {
            return;
        }
        let h = self.hosted.entry(server.to_string()).or_default();
        if h.epoch == epoch && (version < h.version || (version == h.version && version > 0)) {
            return;
        }
        h.epoch = epoch.to_string();
        h.version = version;
        let new: HashSet<String> = robots.into_iter().collect();
        let left: Vec<String> = h.robots.difference(&new).cloned().collect();
        for id in &new {
            self.gone.remove(id);
            self.owner.insert(id.clone(), server.to_string());
        }
        h.robots = new;
        self.remove(server, left, now, None);
    }

    fn remove(&mut self, server: &str, ids: Vec<String>, now: Instant, cause: Option<String>) {
        for id in ids {
            if self.owner.get(&id).is_some_and(|s| s == server) {
                self.owner.remove(&id);
                self.gone.insert(id, (now, cause.clone()));
            }
        }
        prune(&mut self.gone, now, |(t, _)| *t);
    }

    /// This server removed robot `id` at `now`.
    pub fn removed_here(&mut self, id: &str, now: Instant) {
        self.removed_here.insert(id.to_string(), now);
        prune(&mut self.removed_here, now, |t| *t);
    }

    /// Whether this server removed robot `id` less than [`TOMBSTONE`] before `now`.
    pub fn was_mine(&self, id: &str, now: Instant) -> bool {
        recent(&self.removed_here, id, now)
    }

    /// Whether `id` answered for its token: this server, or one whose roster arrived.
    fn verified(&self, id: &str) -> bool {
        id == self.me || self.hosted.contains_key(id)
    }

    /// The world's servers, in byte order: alive tokens whose roster arrived, this
    /// server included.
    pub fn servers(&self) -> Vec<&str> {
        self.servers
            .iter()
            .filter(|s| self.verified(s))
            .map(String::as_str)
            .collect()
    }

    /// Whether some token is neither a server yet nor silent: its roster is on its way,
    /// or it is a stray token. A spawn waits for fresh rosters then (bounded).
    pub fn pending(&self) -> bool {
        self.servers
            .iter()
            .any(|s| !self.verified(s) && !self.silent.contains(s))
    }

    /// A roster query to `server` (`*`: all) is over: every token it covered that has
    /// still sent no roster is silent.
    pub fn unanswered(&mut self, server: &str) {
        let silent: Vec<String> = self
            .servers
            .iter()
            .filter(|s| (server == "*" || *s == server) && !self.verified(s))
            .cloned()
            .collect();
        self.silent.extend(silent);
    }

    /// The world's default server is the server with the smallest id
    /// ([`servers`](Self::servers)).
    pub fn is_default(&self) -> bool {
        self.servers().first().is_none_or(|s| *s == self.me)
    }

    /// Whether another server hosts robot `id` now.
    pub fn elsewhere(&self, id: &str) -> bool {
        self.owner.contains_key(id)
    }

    /// Whether another server removed robot `id` less than [`TOMBSTONE`] before `now`,
    /// and by which request (`None`: not known, learned from a whole roster).
    pub fn removed_elsewhere(&self, id: &str, now: Instant) -> Option<Option<&str>> {
        self.gone
            .get(id)
            .filter(|(t, _)| young(*t, now))
            .map(|(_, cause)| cause.as_deref())
    }
}

/// Whether a removal at `t` is less than [`TOMBSTONE`] before `now`.
fn young(t: Instant, now: Instant) -> bool {
    now.saturating_duration_since(t) < TOMBSTONE
}

fn recent(map: &HashMap<String, Instant>, id: &str, now: Instant) -> bool {
    map.get(id).is_some_and(|t| young(*t, now))
}

/// Drop expired tombstones (`when` of each), at sizes that double (amortised O(1) per
/// insertion).
fn prune<V>(map: &mut HashMap<String, V>, now: Instant, when: impl Fn(&V) -> Instant) {
    if map.len() > 1024 && map.len().is_power_of_two() {
        map.retain(|_, v| young(when(v), now));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ids(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn a_robot_removed_a_moment_ago_still_exists_for_requests() {
        let t0 = Instant::now();
        let mut m = Membership::new("b");
        m.server("a", true);
        assert_eq!(
            m.change("a", ("e", 1), ids(&["x"]), vec![], Some("r".into()), t0),
            Applied::Done
        );
        assert!(m.elsewhere("x") && m.removed_elsewhere("x", t0).is_none());
        m.change("a", ("e", 2), vec![], ids(&["x"]), Some("r".into()), t0);
        assert!(!m.elsewhere("x"));
        assert_eq!(
            m.removed_elsewhere("x", t0 + Duration::from_secs(1)),
            Some(Some("r")),
            "removed by request r"
        );
        assert_eq!(m.removed_elsewhere("x", t0 + TOMBSTONE), None);
        m.change("a", ("e", 3), ids(&["x"]), vec![], Some("r".into()), t0);
        assert!(m.elsewhere("x"));
        assert_eq!(m.removed_elsewhere("never", t0), None);
    }

    #[test]
    fn a_missed_change_asks_for_the_whole_roster() {
        let t0 = Instant::now();
        let mut m = Membership::new("b");
        m.server("a", true);
        m.change("a", ("e", 1), ids(&["x"]), vec![], Some("r".into()), t0);
        assert_eq!(
            m.change("a", ("e", 3), ids(&["z"]), vec![], Some("r".into()), t0),
            Applied::Fetch
        );
        assert!(!m.elsewhere("z"));
        m.roster("a", ("e", 3), ids(&["y", "z"]), t0);
        assert!(!m.elsewhere("x") && m.elsewhere("y") && m.elsewhere("z"));
        // x left, found by the fetch: no request is known to have removed it, so it
        // counts for any request for a moment.
        assert_eq!(m.removed_elsewhere("x", t0), Some(None));
        // Old changes and old rosters are ignored.
        assert_eq!(
            m.change("a", ("e", 2), ids(&["q"]), vec![], Some("r".into()), t0),
            Applied::Done
        );
        m.roster("a", ("e", 1), ids(&["x"]), t0);
        assert!(!m.elsewhere("q") && !m.elsewhere("x"));
        assert_eq!(
            m.change("a", ("e", 4), vec![], ids(&["y"]), Some("r".into()), t0),
            Applied::Done
        );
        assert!(!m.elsewhere("y"));
    }

    #[test]
    fn a_server_that_leaves_takes_its_robots() {
        let t0 = Instant::now();
        let mut m = Membership::new("b");
        m.server("a", true);
        m.roster("a", ("e", 0), vec![], t0);
        assert!(!m.is_default());
        m.change("a", ("e", 1), ids(&["x"]), vec![], Some("r".into()), t0);
        m.server("a", false);
        assert!(m.is_default());
        assert!(!m.elsewhere("x") && m.removed_elsewhere("x", t0).is_none());
        m.server("b", false);
        assert!(
            m.servers().contains(&"b"),
            "a server never leaves its own roster"
        );
    }

    #[test]
    fn a_token_without_a_roster_is_no_server() {
        let t0 = Instant::now();
        let mut m = Membership::new("b");
        m.server("a", true);
        assert!(
            m.is_default(),
            "a stray token does not take over the default"
        );
        assert!(m.pending());
        m.unanswered("*");
        assert!(!m.pending() && m.is_default() && m.servers() == ["b"]);
        m.roster("a", ("e", 0), vec![], t0);
        assert!(!m.is_default(), "a roster makes it a server, silent or not");
        assert_eq!(m.servers(), ["a", "b"]);
        m.server("a", false);
        m.server("a", true);
        assert!(m.pending(), "a token that comes back is asked again");
    }

    #[test]
    fn rosters_of_a_server_without_a_token_are_ignored() {
        let t0 = Instant::now();
        let mut m = Membership::new("b");
        assert_eq!(
            m.change("ghost", ("e", 1), ids(&["x"]), vec![], Some("r".into()), t0),
            Applied::Done
        );
        m.roster("ghost", ("e", 2), ids(&["y"]), t0);
        assert!(!m.elsewhere("x") && !m.elsewhere("y") && m.removed_elsewhere("x", t0).is_none());
        assert_eq!(m.servers(), ["b"], "no roster made it a server");
        // Its token appears: its roster (fetched then) counts.
        m.server("ghost", true);
        m.roster("ghost", ("e", 2), ids(&["y"]), t0);
        assert!(m.elsewhere("y"));
        // Gone: what it sends afterwards is ignored too.
        m.server("ghost", false);
        assert_eq!(
            m.change("ghost", ("e", 3), ids(&["z"]), vec![], Some("r".into()), t0),
            Applied::Done
        );
        assert!(!m.elsewhere("z") && !m.elsewhere("y"));
    }

    #[test]
    fn a_server_restarted_under_its_id_is_asked_for_its_whole_roster() {
        let t0 = Instant::now();
        let mut m = Membership::new("b");
        m.server("a", true);
        m.change("a", ("run1", 1), ids(&["old"]), vec![], None, t0);
        m.change("a", ("run1", 2), ids(&["older"]), vec![], None, t0);
        // The new run's first change: its versions start again at 1.
        assert_eq!(
            m.change("a", ("run2", 1), ids(&["new"]), vec![], None, t0),
            Applied::Fetch
        );
        m.roster("a", ("run2", 1), ids(&["new"]), t0);
        assert!(m.elsewhere("new") && !m.elsewhere("old") && !m.elsewhere("older"));
        assert_eq!(
            m.change("a", ("run2", 2), ids(&["more"]), vec![], None, t0),
            Applied::Done
        );
        assert!(m.elsewhere("more"));
    }

    #[test]
    fn tombstones_are_pruned() {
        let t0 = Instant::now();
        let mut m = Membership::new("a");
        for i in 0..5000 {
            m.removed_here(&format!("r{i}"), t0);
        }
        for i in 0..5000 {
            m.removed_here(&format!("q{i}"), t0 + TOMBSTONE * 2);
        }
        assert!(m.removed_here.len() < 6000, "{}", m.removed_here.len());
        assert!(m.was_mine("q1", t0 + TOMBSTONE * 2));
    }
}
