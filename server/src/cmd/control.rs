//! `control`: pause, resume, reset, rates, mode, odometry reset and the lockstep step.

use crate::cmd::Handled;
use crate::routing::Refusal;
use crate::server::Server;
use fleetsim_proto::batch::Commands;
use fleetsim_proto::codec;
use fleetsim_proto::control::{ClockMode, ControlRequest};
use fleetsim_proto::odometry::OdometryReset;
use fleetsim_proto::{Command, ErrorCode, ProtoError};
use std::collections::BTreeMap;
use std::sync::Arc;

impl Server {
    pub(crate) fn control(&mut self, req: ControlRequest) -> Handled {
        match req {
            ControlRequest::Pause {} => self.clock.paused = true,
            ControlRequest::Resume {} => {
                self.clock.paused = false;
                self.clock.reanchor();
                // A pause is not a silent client: command timeouts start afresh.
                let stamp = self.stamp();
                self.world.restamp(stamp);
            }
            ControlRequest::Reset {} => {
                let stamp = self.stamp();
                self.world.reset(stamp);
                self.clock.world_reset();
                self.clock.reanchor();
                self.publish();
            }
            ControlRequest::SetRate {
                step_hz,
                publish_hz,
                realtime_factor,
            } => {
                // Decoding checked the ranges (fleetsim_proto::limits); check again here
                // so that no other path can set a rate outside them.
                fleetsim_proto::limits::check_rates(step_hz, publish_hz, realtime_factor)?;
                // A sensor scans at most once a step: none may outrun the new rate.
                if let Some(v) = step_hz {
                    self.world.check_sensor_rates(v)?;
                }
                if let Some(v) = step_hz {
                    self.clock.step_hz = v;
                }
                if let Some(v) = publish_hz {
                    self.clock.publish_hz = v;
                }
                if let Some(v) = realtime_factor {
                    self.clock.realtime_factor = v;
                }
                self.clock.reanchor();
            }
            ControlRequest::SetMode { mode } => {
                self.clock.mode = mode;
                self.clock.reanchor();
                let stamp = self.stamp();
                self.world.restamp(stamp);
            }
            ControlRequest::Step {
                steps,
                commands,
                scans,
            } => {
                return self.lockstep(steps, commands, &scans).map(Some);
            }
            ControlRequest::ResetOdometry { ids, pose } => {
                // Robots of other servers (a wildcard request) are theirs to reset.
                let named = !ids.is_empty();
                let mine: Vec<String> = {
                    let m = self.net.membership();
                    ids.into_iter()
                        .filter(|id| self.world.contains(id) || !m.elsewhere(id))
                        .collect()
                };
                let reset = if named && mine.is_empty() {
                    Vec::new()
                } else {
                    self.world.reset_odometry(&mine, pose)?
                };
                self.publish();
                return Ok(Some(codec::encode(&OdometryReset {
                    server: self.cfg.server.clone(),
                    reset,
                })));
            }
        }
        Ok(Some(codec::encode(&self.status())))
    }

    /// Apply `commands` (all or none), take `steps` steps, publish and return the frame
    /// with the latest scans of this server's robots that `scans` names.
    pub(crate) fn lockstep(
        &mut self,
        steps: u32,
        commands: BTreeMap<String, Command>,
        scans: &[String],
    ) -> Result<Vec<u8>, Refusal> {
        self.lockstep_steps(steps, &commands, scans)?;
        let observed = self.latest_scans(scans);
        Ok(self.publish_json(observed))
    }

    /// [`Server::lockstep`] for a binary step: the frame comes back in `encoding` (no
    /// scans). Its robots are found by handle when it names the same robots as the last
    /// binary step (a control loop), else looked up and remembered.
    pub(crate) fn lockstep_batch(
        &mut self,
        steps: u32,
        batch: Commands,
        encoding: codec::FrameEncoding,
    ) -> Result<Vec<u8>, Refusal> {
        self.require_lockstep()?;
        let ids = batch.names.ids();
        let mut handles = match self.batch_handles.take() {
            Some((names, handles)) if Arc::ptr_eq(&names, &batch.names) => handles,
            _ => ids.iter().map(|id| self.world.handle(id)).collect(),
        };
        let mut here = Vec::with_capacity(batch.commands.len());
        let mut elsewhere = Vec::new();
        for (k, cmd) in &batch.commands {
            let k = *k as usize;
            // A robot despawned, or spawned, since the handles were taken: look again.
            if handles[k].is_none_or(|h| self.world.pose(h).is_none()) {
                handles[k] = self.world.handle(&ids[k]);
            }
            match handles[k] {
                Some(h) => here.push((h, cmd)),
                None => elsewhere.push(&ids[k]),
            }
        }
        let result = self.check_known(elsewhere).and_then(|()| {
            let stamp = self.stamp();
            let id_of = |j: usize| batch.names.ids()[batch.commands[j].0 as usize].as_str();
            // Its own robots' commands: this server answers for them (it steps no more).
            self.on_pool(|world| world.command_handles(&here, id_of, stamp))
                .map_err(Refusal::owned)
        });
        self.batch_handles = Some((batch.names.clone(), handles));
        self.counters.commands += result? as u64;
        let taken = self.step_lockstep(steps);
        if taken < steps {
            return Err(shutting_down(taken, steps));
        }
        Ok(self.publish_encoded(encoding))
    }

    /// Refused unless the clock is lockstep.
    fn require_lockstep(&self) -> Result<(), Refusal> {
        if self.clock.mode != ClockMode::Lockstep {
            return Err(Refusal::from(ProtoError::new(
                ErrorCode::WrongMode,
                format!(
                    "`step` needs the lockstep clock; this server runs {} (send {{\"op\":\"set_mode\",\"mode\":\"lockstep\"}} first)",
                    self.clock.mode.as_str()
                ),
            )));
        }
        Ok(())
    }

    fn lockstep_steps(
        &mut self,
        steps: u32,
        commands: &BTreeMap<String, Command>,
        scans: &[String],
    ) -> Result<(), Refusal> {
        self.require_lockstep()?;
        let named = scans.iter().filter(|p| !p.contains('*'));
        self.check_known(commands.keys().chain(named))?;
        let stamp = self.stamp();
        // Its own robots' commands: this server answers for them (it steps no more).
        let applied = self
            .on_pool(|world| world.command_batch(commands.iter(), stamp))
            .map_err(Refusal::owned)?;
        self.counters.commands += applied as u64;
        let taken = self.step_lockstep(steps);
        if taken < steps {
            return Err(shutting_down(taken, steps));
        }
        Ok(())
    }
}

/// A lockstep step cut short by shutdown (its server answers: it stepped fewer).
fn shutting_down(taken: u32, steps: u32) -> Refusal {
    Refusal::owned(ProtoError::new(
        ErrorCode::Internal,
        format!("the server is shutting down: it took {taken} of the {steps} steps"),
    ))
}
