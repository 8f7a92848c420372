//! The world's clock: realtime, fast and lockstep schedules, and the timing statistics.

use fleetsim_proto::control::ClockMode;
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// Steps averaged for the mean step time.
const WINDOW: usize = 1000;

/// When steps are due, and how stepping has gone.
#[derive(Debug)]
pub struct Clock {
    pub mode: ClockMode,
    pub paused: bool,
    pub step_hz: f64,
    pub publish_hz: f64,
    pub realtime_factor: f64,
    /// Realtime steps that started more than one period late.
    pub overruns: u64,
    started: Instant,
    anchor: Instant,
    anchor_steps: u64,
    /// When the next publish tick is due (None: now).
    next_publish: Option<Instant>,
    step_times: VecDeque<f64>,
    step_time_sum: f64,
    step_time_max: f64,
    rtf_mark: (Instant, f64),
    rtf_measured: f64,
}

/// Periods of lateness the realtime schedule catches up (or [`CATCH_UP_WALL`], if
/// longer); beyond that it restarts.
const CATCH_UP: u32 = 10;
/// Lateness always caught up: a request that holds the loop this long (a 100,000-robot
/// spawn takes about 0.1 s) costs no steps, only their punctuality.
const CATCH_UP_WALL: Duration = Duration::from_millis(500);

/// Lateness below which no step counts as an overrun: twice the resolution of the
/// timers the schedule sleeps on (1 ms), so that a sleep rounded up does not count.
const OVERRUN_FLOOR: Duration = Duration::from_millis(2);

/// A wait longer than any run (a year): what a period too long for `Duration` becomes.
const FAR: Duration = Duration::from_secs(365 * 24 * 3600);

/// `s` seconds as a `Duration`, never panicking: negative or NaN is zero, too long is
/// [`FAR`].
fn secs(s: f64) -> Duration {
    if s.is_nan() || s <= 0.0 {
        return Duration::ZERO;
    }
    Duration::try_from_secs_f64(s).unwrap_or(FAR).min(FAR)
}

/// An instant [`FAR`] from now (or now, on a platform whose clock ends sooner).
fn far_future() -> Instant {
    let now = Instant::now();
    now.checked_add(FAR).unwrap_or(now)
}

impl Clock {
    pub fn new(mode: ClockMode, step_hz: f64, publish_hz: f64, realtime_factor: f64) -> Self {
        let now = Instant::now();
        Clock {
            mode,
            paused: false,
            step_hz,
            publish_hz,
            realtime_factor,
            overruns: 0,
            started: now,
            anchor: now,
            anchor_steps: 0,
            next_publish: None,
            step_times: VecDeque::with_capacity(WINDOW),
            step_time_sum: 0.0,
            step_time_max: 0.0,
            rtf_mark: (now, 0.0),
            rtf_measured: 0.0,
        }
    }

    /// Sim seconds per step.
    pub fn dt(&self) -> f64 {
        1.0 / self.step_hz
    }

    /// Whether the next realtime step is already due: the clock is catching up.
    pub fn behind(&self) -> bool {
        self.mode == ClockMode::Realtime && self.next_due().is_some_and(|t| t <= Instant::now())
    }

    /// Wall time between realtime steps.
    pub fn step_period(&self) -> Duration {
        self.period()
    }

    /// Wall time between realtime steps. (The rates are bounded by
    /// [`fleetsim_proto::limits`]; a value no `Duration` holds still cannot panic.)
    fn period(&self) -> Duration {
        secs(self.dt() / self.realtime_factor)
    }

    /// When the next step is due on its own; `None` in lockstep or while paused.
    pub fn next_due(&self) -> Option<Instant> {
        if self.paused {
            return None;
        }
        match self.mode {
            ClockMode::Lockstep => None,
            ClockMode::Fast => Some(Instant::now()),
            ClockMode::Realtime => {
                let steps = u32::try_from(self.anchor_steps).unwrap_or(u32::MAX);
                let ahead = self.period().checked_mul(steps).unwrap_or(FAR);
                Some(self.anchor.checked_add(ahead).unwrap_or_else(far_future))
            }
        }
    }

    /// Start the schedule afresh from now (after a pause, a rate or mode change).
    pub fn reanchor(&mut self) {
        self.anchor = Instant::now();
        self.anchor_steps = 0;
    }

    /// Record a step that started at `began` and took `took`; `sim_time` after it.
    pub fn stepped(&mut self, began: Instant, took: Duration, sim_time: f64) {
        let us = took.as_secs_f64() * 1e6;
        if self.step_times.len() == WINDOW {
            self.step_time_sum -= self.step_times.pop_front().unwrap_or(0.0);
        }
        self.step_times.push_back(us);
        self.step_time_sum += us;
        self.step_time_max = self.step_time_max.max(us);
        if self.mode == ClockMode::Realtime && !self.paused {
            let due = self.next_due().unwrap_or(began);
            self.anchor_steps += 1;
            // Behind by more than a period, and by more than the timer's resolution (at
            // high step rates every step is a little late): count it. Catch up (steps
            // back to back, each with its publish tick) while behind by at most CATCH_UP
            // periods or CATCH_UP_WALL, so that jitter does not slow sim time; beyond
            // that, drop the backlog.
            let late = began.saturating_duration_since(due);
            if late > self.period().max(OVERRUN_FLOOR) {
                self.overruns += 1;
            }
            if late > self.period().saturating_mul(CATCH_UP).max(CATCH_UP_WALL) {
                self.reanchor();
            }
        }
        let (mark, mark_sim) = self.rtf_mark;
        let wall = mark.elapsed().as_secs_f64();
        if wall >= 1.0 {
            self.rtf_measured = (sim_time - mark_sim) / wall;
            self.rtf_mark = (Instant::now(), sim_time);
        }
    }

    /// The sim-time mark is reset with the world (reset sets time to 0).
    pub fn world_reset(&mut self) {
        self.rtf_mark = (Instant::now(), 0.0);
    }

    /// Whether a publish tick is due now (wall-clock `publish_hz`), give or take half a
    /// step period of real time, so that steps landing a little early on their own
    /// schedule do not skip a tick.
    pub fn publish_due(&self) -> bool {
        let slack = self.publish_slack();
        self.next_publish
            .is_none_or(|t| t.saturating_duration_since(Instant::now()) <= slack)
    }

    /// Whether the due publish tick is late by a whole publish period or more: a frame
    /// that must go out even while late steps catch up (a loop at a step rate near the
    /// timer's resolution is always a little behind, and would otherwise never publish).
    pub fn publish_overdue(&self) -> bool {
        let period = secs(1.0 / self.publish_hz);
        self.next_publish
            .is_none_or(|t| Instant::now().saturating_duration_since(t) >= period)
    }

    /// The next publish tick one publish period from now.
    pub fn restart_publish_schedule(&mut self) {
        let now = Instant::now();
        self.next_publish = Some(
            now.checked_add(secs(1.0 / self.publish_hz))
                .unwrap_or_else(far_future),
        );
    }

    /// How early [`Clock::publish_due`] takes a tick: half a realtime step period; none
    /// in fast mode, whose steps follow each other without a schedule.
    fn publish_slack(&self) -> Duration {
        match self.mode {
            ClockMode::Fast => Duration::ZERO,
            _ => secs(0.5 / (self.step_hz * self.realtime_factor)),
        }
    }

    /// A frame went out: the next tick is due one period after this one was (not after
    /// now), so publishing at the step rate publishes every step, also while late steps
    /// catch up; ticks missed by more than [`CATCH_UP`] periods are skipped.
    pub fn published(&mut self) {
        let now = Instant::now();
        let period = secs(1.0 / self.publish_hz);
        let from_now = now.checked_add(period).unwrap_or_else(far_future);
        let next = self
            .next_publish
            .unwrap_or(now)
            .checked_add(period)
            .unwrap_or(from_now);
        // Far behind: skip. Ahead of now by more than a period (frames published off the
        // schedule, by lockstep steps or a reset): the schedule starts from now. A tick
        // taken early by up to the slack keeps the schedule (restarting it from now
        // would shorten every period by that much).
        let behind = now.saturating_duration_since(next);
        let ahead = next.saturating_duration_since(from_now);
        let next = if behind >= period.saturating_mul(CATCH_UP) || ahead > self.publish_slack() {
            from_now
        } else {
            next
        };
        self.next_publish = Some(next);
    }

    /// The clock command timeouts are measured on: wall seconds since start. (They
    /// apply in realtime and fast mode only: in lockstep nothing moves unless a client
    /// steps, so commands hold until replaced.)
    pub fn stamp(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    pub fn step_time_mean_us(&self) -> f64 {
        if self.step_times.is_empty() {
            0.0
        } else {
            self.step_time_sum / self.step_times.len() as f64
        }
    }

    pub fn step_time_max_us(&self) -> f64 {
        self.step_time_max
    }

    pub fn realtime_factor_measured(&self) -> f64 {
        self.rtf_measured
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extreme_rates_never_panic() {
        for (step, publish, rtf) in [
            (1e-300, 1e-300, 1e-300),
            (1e300, 1e300, 1e300),
            (1e-22, 1e-19, 1e-19),
            (f64::NAN, f64::INFINITY, 0.0),
        ] {
            let mut c = Clock::new(ClockMode::Realtime, step, publish, rtf);
            let now = Instant::now();
            for _ in 0..3 {
                let _ = c.next_due();
                c.stepped(now, Duration::from_micros(5), 1.0);
                let _ = c.publish_due();
                c.published();
            }
        }
    }

    #[test]
    fn frames_published_off_schedule_do_not_push_the_next_tick_away() {
        // A thousand lockstep steps publish a thousand frames in no time; a switch to
        // realtime must still publish within a period.
        let mut c = Clock::new(ClockMode::Lockstep, 100.0, 20.0, 1.0);
        for _ in 0..1000 {
            c.published();
        }
        let next = c.next_publish.expect("scheduled");
        assert!(next <= Instant::now() + Duration::from_millis(50));
    }

    #[test]
    fn ticks_taken_as_they_fall_due_never_outpace_the_publish_rate() {
        // A loop that asks at every turn, as the fast mode's does between its steps, and
        // the realtime mode's on steps half a step period early: over 0.3 s at 100 Hz, at
        // most 31 ticks (a slow host can only take fewer).
        for mode in [ClockMode::Fast, ClockMode::Realtime] {
            let mut c = Clock::new(mode, 100.0, 100.0, 1.0);
            let start = Instant::now();
            let mut ticks = 0;
            while start.elapsed() < Duration::from_millis(300) {
                if c.publish_due() {
                    c.published();
                    ticks += 1;
                }
                std::thread::sleep(Duration::from_micros(200));
            }
            assert!(ticks <= 31, "{mode:?}: {ticks} ticks in 0.3 s at 100 Hz");
            assert!(ticks >= 1, "{mode:?}: no tick");
        }
    }

    #[test]
    fn on_schedule_the_next_tick_is_one_period_after_the_last_due() {
        let mut c = Clock::new(ClockMode::Realtime, 100.0, 100.0, 1.0);
        c.published();
        let first = c.next_publish.expect("scheduled");
        // published a little late: the next tick keeps the schedule
        std::thread::sleep(Duration::from_millis(12));
        c.published();
        let second = c.next_publish.expect("scheduled");
        assert_eq!(second - first, Duration::from_millis(10));
    }
}
