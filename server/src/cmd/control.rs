//! `control`: pause, resume, reset, rates, mode, odometry reset and the lockstep step.

use crate::cmd::Handled;
use crate::routing::Refusal;
use crate::server::Server;
use fleetsim_proto::codec;
use fleetsim_proto::control::{ClockMode, ControlRequest};
use fleetsim_proto::odometry::OdometryReset;
use fleetsim_proto::{Command, ErrorCode, ProtoError};
use std::collections::BTreeMap;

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
    /// scans).
    pub(crate) fn lockstep_encoded(
        &mut self,
        steps: u32,
        commands: BTreeMap<String, Command>,
        encoding: codec::FrameEncoding,
    ) -> Result<Vec<u8>, Refusal> {
        self.lockstep_steps(steps, &commands, &[])?;
        Ok(self.publish_encoded(encoding))
    }

    fn lockstep_steps(
        &mut self,
        steps: u32,
        commands: &BTreeMap<String, Command>,
        scans: &[String],
    ) -> Result<(), Refusal> {
        if self.clock.mode != ClockMode::Lockstep {
            return Err(Refusal::from(ProtoError::new(
                ErrorCode::WrongMode,
                format!(
                    "`step` needs the lockstep clock; this server runs {} (send {{\"op\":\"set_mode\",\"mode\":\"lockstep\"}} first)",
                    self.clock.mode.as_str()
                ),
            )));
        }
        let named = scans.iter().filter(|p| !p.contains('*'));
        self.check_known(commands.keys().chain(named))?;
        let stamp = self.stamp();
        let applied = self.world.command_batch(commands.iter(), stamp)?;
        self.counters.commands += applied as u64;
        self.step_lockstep(steps);
        Ok(())
    }
}
