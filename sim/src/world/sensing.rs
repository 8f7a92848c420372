//! The robots' sensors: when each one is due, its scans taken at the end of a step
//! (in parallel over sensors, bit-identical for any thread count), and the latest kept.

use crate::collide::{shape::Shape, Bodies, Static};
use crate::rng::Rng;
use fleetsim_proto::sensor::{LidarSpec, SensorSpec};
use nalgebra::Isometry2;
use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;

/// One scan as the world took it.
#[derive(Debug, Clone, PartialEq)]
pub struct Scan {
    /// Sim time at the end of the step it was taken in.
    pub time: f64,
    /// `world_from_sensor` then.
    pub world_from_sensor: Isometry2<f64>,
    /// One range per beam (REP 117: +∞ no return, −∞ too near).
    pub ranges: Vec<f32>,
}

/// One sensor on one robot.
#[derive(Debug, Clone)]
struct Mount {
    spec: Arc<LidarSpec>,
    beams: Arc<crate::sense::Beams>,
    /// The sensor's own stream: the robot's seed and the sensor's place.
    seed: u64,
    /// Sim time at which it scans next (at the end of the first step at or after it).
    next: f64,
    /// Scans taken since spawn or reset: each draws its noise from its own seed.
    taken: u64,
    latest: Option<Arc<Scan>>,
    /// Scans taken since the last [`Sensors::take_fresh`], with their place in the order
    /// they were taken in: the newest [`FRESH_PER_SENSOR`].
    fresh: VecDeque<(u64, Arc<Scan>)>,
}

/// A robot's sensors, as its spec gave them.
#[derive(Debug, Clone)]
struct Carried {
    specs: Vec<SensorSpec>,
    mounts: Vec<Mount>,
}

/// Scans waiting for [`Sensors::take_fresh`], at most this many per sensor.
const FRESH_PER_SENSOR: usize = 4;

/// Every robot's sensors, by slot (in slot order, so that rounds repeat).
#[derive(Debug, Default)]
pub(super) struct Sensors {
    by_slot: BTreeMap<u32, Carried>,
    mounts: usize,
    /// No sensor is due before this.
    earliest: f64,
    /// Scans taken since spawn: the order of the fresh scans of all sensors.
    taken: u64,
    /// Fresh scans waiting, over all sensors.
    waiting: usize,
    /// Fresh scans dropped because nobody took them in time.
    pub dropped: u64,
}

/// A scan to take this round.
struct Job {
    slot: u32,
    index: usize,
    spec: Arc<LidarSpec>,
    beams: Arc<crate::sense::Beams>,
    pose: Isometry2<f64>,
    seed: u64,
}

impl Sensors {
    pub fn is_empty(&self) -> bool {
        self.mounts == 0
    }

    /// Every robot's sensors against a step rate (each scans at most once a step): the
    /// first robot, by slot, whose sensor is faster, and why.
    pub fn check_rates(&self, step_hz: f64) -> Result<(), (u32, fleetsim_proto::ProtoError)> {
        for (&slot, c) in &self.by_slot {
            fleetsim_proto::sensor::check_rates(&c.specs, step_hz).map_err(|e| (slot, e))?;
        }
        Ok(())
    }

    /// Record a spawned robot's sensors; each scans first at the end of the next step.
    /// `seed` is the robot's stream (from the world seed and its id).
    pub fn spawned(&mut self, slot: u32, sensors: &[SensorSpec], seed: u64, now: f64) {
        if sensors.is_empty() {
            return;
        }
        let mounts = sensors
            .iter()
            .enumerate()
            .map(|(k, s)| match s {
                SensorSpec::Lidar(l) => Mount {
                    spec: Arc::new(l.clone()),
                    beams: Arc::new(crate::sense::Beams::new(l)),
                    seed: Rng(seed ^ (k as u64 + 1).wrapping_mul(0xD6E8_FEB8_6659_FD93)).next(),
                    next: now,
                    taken: 0,
                    latest: None,
                    fresh: VecDeque::new(),
                },
            })
            .collect::<Vec<_>>();
        self.mounts += mounts.len();
        self.earliest = self.earliest.min(now);
        self.by_slot.insert(
            slot,
            Carried {
                specs: sensors.to_vec(),
                mounts,
            },
        );
    }

    pub fn despawned(&mut self, slot: u32) {
        if let Some(c) = self.by_slot.remove(&slot) {
            self.mounts -= c.mounts.len();
            self.waiting -= c.mounts.iter().map(|m| m.fresh.len()).sum::<usize>();
        }
    }

    /// The sensors of the robot in `slot`, as spawned.
    pub fn specs(&self, slot: u32) -> Vec<SensorSpec> {
        self.by_slot
            .get(&slot)
            .map_or_else(Vec::new, |c| c.specs.clone())
    }

    /// Everything back to spawn: each sensor scans at the end of the first step, its
    /// noise stream from the start.
    pub fn reset(&mut self) {
        for c in self.by_slot.values_mut() {
            for m in &mut c.mounts {
                m.next = 0.0;
                m.taken = 0;
                m.latest = None;
                m.fresh.clear();
            }
        }
        self.earliest = 0.0;
        self.waiting = 0;
    }

    /// Whether a sensor is due at sim time `now` (a step of `dt` just ended).
    pub fn due(&self, now: f64, dt: f64) -> bool {
        self.mounts > 0 && now + 0.5 * dt >= self.earliest
    }

    /// The steps of `dt` from `now` until a sensor is due (at least 1).
    pub fn steps_until_due(&self, now: f64, dt: f64) -> u64 {
        if self.mounts == 0 || dt <= 0.0 {
            return u64::MAX;
        }
        let k = ((self.earliest - 0.5 * dt - now) / dt).ceil();
        if k.is_finite() && k >= 1.0 {
            // Far-off sensors (a slow rate): bounded, the caller steps again.
            k.min(1e9) as u64
        } else {
            1
        }
    }

    /// Take the scans due at `now`: `pose_of` gives a robot's `world_from_robot` by
    /// slot, `bodies` every robot's footprint by slot (and the other servers'). Scans run
    /// in parallel over sensors (feature `parallel`), each from its own seed: the same for
    /// any thread count.
    pub fn sense(
        &mut self,
        now: f64,
        dt: f64,
        pose_of: impl Fn(u32) -> Option<Isometry2<f64>>,
        statics: Option<&Static>,
        bodies: impl FnOnce() -> Vec<(Shape, u32)>,
    ) {
        if !self.due(now, dt) {
            return;
        }
        let mut jobs = Vec::new();
        for (&slot, c) in &mut self.by_slot {
            for (index, m) in c.mounts.iter_mut().enumerate() {
                if now + 0.5 * dt < m.next {
                    continue;
                }
                let Some(pose) = pose_of(slot) else { continue };
                let period = 1.0 / m.spec.rate_hz;
                m.next = if m.next + period + 0.5 * dt > now {
                    m.next + period
                } else {
                    now + period
                };
                let seed = Rng(m.seed ^ m.taken.wrapping_mul(0x9E37_79B9_7F4A_7C15)).next();
                m.taken += 1;
                jobs.push(Job {
                    slot,
                    index,
                    spec: m.spec.clone(),
                    beams: m.beams.clone(),
                    pose,
                    seed,
                });
            }
        }
        self.earliest = self
            .by_slot
            .values()
            .flat_map(|c| c.mounts.iter().map(|m| m.next))
            .fold(f64::INFINITY, f64::min);
        if jobs.is_empty() {
            return;
        }
        let bodies = Bodies::new(bodies());
        let take = |j: &Job| {
            let ranges = crate::sense::scan_with(
                &j.beams,
                &j.spec,
                &j.pose,
                statics,
                Some((&bodies, j.slot)),
                j.seed,
            );
            let mount = Isometry2::new(
                nalgebra::Vector2::new(j.spec.pose[0], j.spec.pose[1]),
                j.spec.pose[2],
            );
            Arc::new(Scan {
                time: now,
                world_from_sensor: j.pose * mount,
                ranges,
            })
        };
        #[cfg(feature = "parallel")]
        let scans: Vec<Arc<Scan>> = {
            use rayon::prelude::*;
            jobs.par_iter().with_min_len(4).map(take).collect()
        };
        #[cfg(not(feature = "parallel"))]
        let scans: Vec<Arc<Scan>> = jobs.iter().map(take).collect();
        for (j, scan) in jobs.iter().zip(scans) {
            let Some(m) = self
                .by_slot
                .get_mut(&j.slot)
                .and_then(|c| c.mounts.get_mut(j.index))
            else {
                continue;
            };
            m.latest = Some(scan.clone());
            // A sensor faster than the publish ticks loses its own oldest scan.
            if m.fresh.len() == FRESH_PER_SENSOR {
                m.fresh.pop_front();
                self.dropped += 1;
            } else {
                self.waiting += 1;
            }
            m.fresh.push_back((self.taken, scan));
            self.taken += 1;
        }
    }

    /// The scans taken since the last call (the newest [`FRESH_PER_SENSOR`] of each
    /// sensor), oldest first: slot, the sensor's spec, scan.
    pub fn take_fresh(&mut self) -> Vec<(u32, Arc<LidarSpec>, Arc<Scan>)> {
        if self.waiting == 0 {
            return Vec::new();
        }
        self.waiting = 0;
        let mut out: Vec<(u64, u32, Arc<LidarSpec>, Arc<Scan>)> = Vec::new();
        for (&slot, c) in &mut self.by_slot {
            for m in &mut c.mounts {
                out.extend(
                    m.fresh
                        .drain(..)
                        .map(|(k, scan)| (k, slot, m.spec.clone(), scan)),
                );
            }
        }
        out.sort_unstable_by_key(|e| e.0);
        out.into_iter()
            .map(|(_, slot, spec, scan)| (slot, spec, scan))
            .collect()
    }

    /// The latest scan of each sensor of the robot in `slot` (none before its first).
    pub fn latest(&self, slot: u32) -> Vec<(Arc<LidarSpec>, Arc<Scan>)> {
        self.by_slot.get(&slot).map_or_else(Vec::new, |c| {
            c.mounts
                .iter()
                .filter_map(|m| Some((m.spec.clone(), m.latest.clone()?)))
                .collect()
        })
    }
}
