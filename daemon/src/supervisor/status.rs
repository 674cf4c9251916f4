//! The answer to status queries (`mimic status`, `mimic jitter`): the loop's state and
//! statistics, cumulative and over the current window, the arm as the last telemetry sample
//! shows it, the stored skills, the daemon's memory.

use std::time::Instant;

use mimic_shm_schema::{CommandResponse, Name, StatusMsg, TelemetryMsg, MAX_LISTED_SKILLS};

use crate::rt::stats::StatsSnapshot;
use crate::rt::Clock;
use crate::supervisor::store::SkillStore;
use crate::supervisor::wire::loop_stats;

/// A statistics window: when it began and the loop's counters then.
#[derive(Debug, Clone, Copy)]
pub struct Window {
    start: Instant,
    base: StatsSnapshot,
}

impl Window {
    /// A window starting now, at the loop's counters `base`.
    pub fn starting_at(base: StatsSnapshot) -> Window {
        Window {
            start: Instant::now(),
            base,
        }
    }
}

/// What a status answer is made of.
#[derive(Debug, Clone, Copy)]
pub struct StatusInputs<'a> {
    /// The loop's statistics now.
    pub stats: &'a StatsSnapshot,
    /// The current statistics window.
    pub window: &'a Window,
    /// The loop's clock.
    pub clock: Clock,
    /// Telemetry samples the loop could not publish.
    pub telemetry_dropped: u64,
    /// The stored skills.
    pub store: &'a SkillStore,
    /// The latest telemetry sample, if any arrived.
    pub last_sample: Option<&'a TelemetryMsg>,
}

/// Fills the status and skill list of `resp`.
pub fn fill_status(resp: &mut CommandResponse, i: &StatusInputs<'_>) {
    let s = i.stats;
    let b = &i.window.base;
    let mut st = StatusMsg {
        state: s.state.code(),
        realtime: u32::from(i.clock == Clock::Realtime),
        run_id: s.run_id,
        ticks: s.ticks_executed,
        sim_time: s.sim_time,
        q: [0.0; 7],
        tcp: [0.0; 7],
        gripper_width_m: 0.0,
        total: loop_stats(
            &s.cumulative,
            s.ticks_executed,
            s.ticks_skipped,
            s.periods_elapsed,
            s.overruns,
            i.telemetry_dropped,
            0.0,
        ),
        window: loop_stats(
            &s.window,
            s.ticks_executed - b.ticks_executed.min(s.ticks_executed),
            s.ticks_skipped - b.ticks_skipped.min(s.ticks_skipped),
            s.periods_elapsed - b.periods_elapsed.min(s.periods_elapsed),
            s.overruns - b.overruns.min(s.overruns),
            i.telemetry_dropped,
            i.window.start.elapsed().as_secs_f64(),
        ),
        pid: std::process::id(),
        n_skills: i.store.len() as u32,
        rss_bytes: rss_bytes(),
        reserved: [0; 64],
    };
    if let Some(t) = i.last_sample {
        st.q = t.q;
        st.tcp = t.tcp_actual;
        st.gripper_width_m = t.gripper_width_m;
    }
    resp.status = st;
    let mut n = 0;
    for (slot, name) in resp.skills.iter_mut().zip(i.store.names()) {
        *slot = Name::truncated(name);
        n += 1;
    }
    resp.n_skills = n.min(MAX_LISTED_SKILLS) as u32;
}

/// Resident set size of this process in bytes (0 if unknown).
pub fn rss_bytes() -> u64 {
    let page = 4096;
    std::fs::read_to_string("/proc/self/statm")
        .ok()
        .and_then(|s| {
            s.split_whitespace()
                .nth(1)
                .and_then(|v| v.parse::<u64>().ok())
        })
        .map_or(0, |pages| pages * page)
}
