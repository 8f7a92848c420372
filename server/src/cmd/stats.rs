//! `stats`: the clock status and the server's counters; `map`: its static geometry.

use crate::server::Server;
use fleetsim_proto::control::{ClockStatus, MapReply, Stats};

impl Server {
    pub(crate) fn status(&self) -> ClockStatus {
        ClockStatus {
            server: self.cfg.server.clone(),
            mode: self.clock.mode,
            paused: self.clock.paused,
            step_hz: self.clock.step_hz,
            publish_hz: self.clock.publish_hz,
            realtime_factor: self.clock.realtime_factor,
            step: self.world.steps(),
            time: self.world.time(),
        }
    }

    pub(crate) fn stats(&self) -> Stats {
        let mut inbound = self.net.inbound();
        inbound.commands_refused = self.counters.refused;
        Stats {
            server: self.cfg.server.clone(),
            world: self.cfg.name.clone(),
            clock: self.status(),
            robots: self.world.len(),
            realtime_factor_measured: self.clock.realtime_factor_measured(),
            step_time_us_mean: self.clock.step_time_mean_us(),
            step_time_us_max: self.clock.step_time_max_us(),
            overruns: self.clock.overruns,
            commands: self.counters.commands,
            inbound,
            frames_published: self.net.frames_published(),
            errors: self.counters.errors.clone(),
            errors_total: self.counters.errors.values().sum(),
            contacts: self.counters.contacts,
            scans_published: self.net.scans_counted().0,
            scans_dropped: self.net.scans_counted().1 + self.world.scans_dropped(),
            ros2_published: self.net.ros2_counted().0,
            ros2_dropped: self.net.ros2_counted().1,
        }
    }

    pub(crate) fn map(&self) -> MapReply {
        MapReply {
            server: self.cfg.server.clone(),
            collisions: self.world.collisions(),
            obstacles: self
                .world
                .statics()
                .map(|s| s.obstacles())
                .unwrap_or_default(),
            grid: self.world.statics().and_then(|s| s.map().cloned()),
        }
    }
}
