//! Loop statistics: preallocated HdrHistograms on the real-time thread, published as atomics.
//!
//! The RT thread owns [`LoopStats`] (histograms are allocated once, auto-resize off, values
//! beyond the range saturate). Every `publish_every_ticks` ticks it writes a consistent
//! snapshot into [`SharedStats`] under a sequence lock, so readers (`mimic status`,
//! `mimic jitter`) never block the loop and never see a torn snapshot.

use std::sync::atomic::{AtomicBool, AtomicI32, AtomicU32, AtomicU64, Ordering};

use hdrhistogram::Histogram;

use mimic_shm_schema::ExecState;

/// Largest value a histogram tracks, ns (1 s); larger values are recorded as 1 s.
pub const HIST_MAX_NS: u64 = 1_000_000_000;
/// Significant digits kept by each histogram.
pub const HIST_SIGFIG: u8 = 3;

/// p50/p99/p99.9/max of one quantity, nanoseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Percentiles {
    /// Number of recorded values.
    pub count: u64,
    /// Median, ns.
    pub p50_ns: u64,
    /// 99th percentile, ns.
    pub p99_ns: u64,
    /// 99.9th percentile, ns.
    pub p999_ns: u64,
    /// Largest value, ns.
    pub max_ns: u64,
}

impl Percentiles {
    fn of(h: &Histogram<u64>) -> Percentiles {
        if h.is_empty() {
            return Percentiles::default();
        }
        Percentiles {
            count: h.len(),
            p50_ns: h.value_at_quantile(0.5),
            p99_ns: h.value_at_quantile(0.99),
            p999_ns: h.value_at_quantile(0.999),
            max_ns: h.max(),
        }
    }
}

/// Timing distributions over one interval (cumulative, or since the last window reset).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct TimingStats {
    /// How late the thread woke up relative to its absolute deadline.
    pub wakeup_lateness: Percentiles,
    /// Work per tick: commands, executor, IK, `mj_step`, telemetry.
    pub compute: Percentiles,
    /// Wall-clock time between the starts of consecutive ticks.
    pub period: Percentiles,
}

/// A consistent copy of [`SharedStats`].
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StatsSnapshot {
    /// Executor state.
    #[serde(with = "state_serde")]
    pub state: ExecState,
    /// Current or last run id (0: none yet).
    pub run_id: u64,
    /// Ticks executed since the loop started (each one `mj_step`).
    pub ticks_executed: u64,
    /// Periods skipped by the overrun policy (never simulated).
    pub ticks_skipped: u64,
    /// Periods elapsed since the loop started; always `ticks_executed + ticks_skipped`.
    pub periods_elapsed: u64,
    /// Ticks that finished after the next deadline (the loop fell behind).
    pub overruns: u64,
    /// Commands consumed from the command queue.
    pub commands: u64,
    /// Events dropped because the event queue was full.
    pub events_dropped: u64,
    /// Simulated time, s.
    pub sim_time: f64,
    /// Ticks recorded into the current window.
    pub window_ticks: u64,
    /// Distributions since the loop started.
    pub cumulative: TimingStats,
    /// Distributions since the last `ResetWindow`.
    pub window: TimingStats,
    /// Linux thread id of the real-time thread (0 until it runs).
    pub rt_tid: i32,
    /// The world is at rest and the loop holds it without stepping (see `rt`): the realtime
    /// clock ticks on cheaply, the fast clock sleeps until a command arrives.
    #[serde(default)]
    pub holding_still: bool,
}

/// The state by its name ([`ExecState::name`]).
mod state_serde {
    use mimic_shm_schema::ExecState;
    pub fn serialize<S: serde::Serializer>(s: &ExecState, ser: S) -> Result<S::Ok, S::Error> {
        ser.serialize_str(s.name())
    }
    pub fn deserialize<'de, D: serde::Deserializer<'de>>(de: D) -> Result<ExecState, D::Error> {
        let s = <String as serde::Deserialize>::deserialize(de)?;
        ExecState::from_name(&s)
            .ok_or_else(|| serde::de::Error::custom(format!("unknown executor state {s:?}")))
    }
}

#[derive(Default)]
struct AtomicPercentiles {
    count: AtomicU64,
    p50: AtomicU64,
    p99: AtomicU64,
    p999: AtomicU64,
    max: AtomicU64,
}

impl AtomicPercentiles {
    fn store(&self, p: &Percentiles) {
        self.count.store(p.count, Ordering::Relaxed);
        self.p50.store(p.p50_ns, Ordering::Relaxed);
        self.p99.store(p.p99_ns, Ordering::Relaxed);
        self.p999.store(p.p999_ns, Ordering::Relaxed);
        self.max.store(p.max_ns, Ordering::Relaxed);
    }
    fn load(&self) -> Percentiles {
        Percentiles {
            count: self.count.load(Ordering::Relaxed),
            p50_ns: self.p50.load(Ordering::Relaxed),
            p99_ns: self.p99.load(Ordering::Relaxed),
            p999_ns: self.p999.load(Ordering::Relaxed),
            max_ns: self.max.load(Ordering::Relaxed),
        }
    }
}

/// Statistics written by the RT thread and read by anyone, lock-free.
///
/// Written under a sequence lock (odd = write in progress); [`SharedStats::snapshot`] retries
/// until it reads a consistent copy.
#[derive(Default)]
pub struct SharedStats {
    seq: AtomicU64,
    state: AtomicU32,
    run_id: AtomicU64,
    ticks_executed: AtomicU64,
    ticks_skipped: AtomicU64,
    periods_elapsed: AtomicU64,
    overruns: AtomicU64,
    commands: AtomicU64,
    events_dropped: AtomicU64,
    sim_time_bits: AtomicU64,
    window_ticks: AtomicU64,
    // [cumulative lateness, compute, period, window lateness, compute, period]
    hist: [AtomicPercentiles; 6],
    rt_tid: AtomicI32,
    holding_still: AtomicBool,
}

impl std::fmt::Debug for SharedStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SharedStats")
            .field("snapshot", &self.snapshot())
            .finish()
    }
}

impl SharedStats {
    /// Empty statistics (all zero, state `Idle`).
    pub fn new() -> SharedStats {
        SharedStats::default()
    }

    /// A consistent copy of the current values; never blocks the writer.
    pub fn snapshot(&self) -> StatsSnapshot {
        loop {
            let s0 = self.seq.load(Ordering::Acquire);
            if s0 & 1 == 1 {
                std::hint::spin_loop();
                continue;
            }
            let snap = self.read_fields();
            std::sync::atomic::fence(Ordering::Acquire);
            if self.seq.load(Ordering::Relaxed) == s0 {
                return snap;
            }
        }
    }

    fn read_fields(&self) -> StatsSnapshot {
        StatsSnapshot {
            // Only the loop writes it, always a valid state.
            state: ExecState::from_u32(self.state.load(Ordering::Relaxed))
                .unwrap_or(ExecState::Terminated),
            run_id: self.run_id.load(Ordering::Relaxed),
            ticks_executed: self.ticks_executed.load(Ordering::Relaxed),
            ticks_skipped: self.ticks_skipped.load(Ordering::Relaxed),
            periods_elapsed: self.periods_elapsed.load(Ordering::Relaxed),
            overruns: self.overruns.load(Ordering::Relaxed),
            commands: self.commands.load(Ordering::Relaxed),
            events_dropped: self.events_dropped.load(Ordering::Relaxed),
            sim_time: f64::from_bits(self.sim_time_bits.load(Ordering::Relaxed)),
            window_ticks: self.window_ticks.load(Ordering::Relaxed),
            cumulative: TimingStats {
                wakeup_lateness: self.hist[0].load(),
                compute: self.hist[1].load(),
                period: self.hist[2].load(),
            },
            window: TimingStats {
                wakeup_lateness: self.hist[3].load(),
                compute: self.hist[4].load(),
                period: self.hist[5].load(),
            },
            rt_tid: self.rt_tid.load(Ordering::Relaxed),
            holding_still: self.holding_still.load(Ordering::Relaxed),
        }
    }

    pub(crate) fn set_tid(&self, tid: i32) {
        self.rt_tid.store(tid, Ordering::Release);
    }

    /// Linux thread id of the real-time thread (0 until it has started).
    pub fn rt_tid(&self) -> i32 {
        self.rt_tid.load(Ordering::Acquire)
    }

    fn begin(&self) {
        self.seq.fetch_add(1, Ordering::AcqRel);
        std::sync::atomic::fence(Ordering::Release);
    }

    fn end(&self) {
        self.seq.fetch_add(1, Ordering::Release);
    }
}

/// Scalar counters the loop hands to [`LoopStats::publish`].
#[derive(Clone, Copy, Debug, Default)]
pub struct Counters {
    /// Executor state.
    pub state: ExecState,
    /// Current or last run id.
    pub run_id: u64,
    /// Executed ticks.
    pub ticks_executed: u64,
    /// Skipped periods.
    pub ticks_skipped: u64,
    /// Periods elapsed, from the deadline arithmetic (`(deadline − t0) / period`).
    pub periods_elapsed: u64,
    /// Overruns.
    pub overruns: u64,
    /// Commands consumed.
    pub commands: u64,
    /// Events dropped.
    pub events_dropped: u64,
    /// Simulated time, s.
    pub sim_time: f64,
    /// Whether the loop holds a world at rest without stepping it.
    pub holding_still: bool,
}

/// The RT thread's histograms; allocated once in [`LoopStats::new`], never resized.
pub struct LoopStats {
    // [cumulative lateness, compute, period, window lateness, compute, period]
    hist: [Histogram<u64>; 6],
    cached: [Percentiles; 6],
    window_ticks: u64,
    next_refresh: usize,
}

impl std::fmt::Debug for LoopStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LoopStats")
            .field("cached", &self.cached)
            .finish()
    }
}

impl LoopStats {
    /// Allocates the six histograms (1 ns … 1 s, 3 significant digits, no auto-resize).
    pub fn new() -> Result<LoopStats, hdrhistogram::CreationError> {
        let mk = || -> Result<Histogram<u64>, hdrhistogram::CreationError> {
            let mut h = Histogram::<u64>::new_with_bounds(1, HIST_MAX_NS, HIST_SIGFIG)?;
            h.auto(false);
            Ok(h)
        };
        Ok(LoopStats {
            hist: [mk()?, mk()?, mk()?, mk()?, mk()?, mk()?],
            cached: [Percentiles::default(); 6],
            window_ticks: 0,
            next_refresh: 0,
        })
    }

    /// Records one tick's timings (ns); `period_ns` is `None` for the first tick.
    pub fn record(&mut self, lateness_ns: u64, compute_ns: u64, period_ns: Option<u64>) {
        // Histograms start at 1 ns; a zero lateness (fast clock) is recorded as 1 ns.
        let l = lateness_ns.clamp(1, HIST_MAX_NS);
        let c = compute_ns.clamp(1, HIST_MAX_NS);
        self.hist[0].saturating_record(l);
        self.hist[3].saturating_record(l);
        self.hist[1].saturating_record(c);
        self.hist[4].saturating_record(c);
        if let Some(p) = period_ns {
            let p = p.clamp(1, HIST_MAX_NS);
            self.hist[2].saturating_record(p);
            self.hist[5].saturating_record(p);
        }
        self.window_ticks += 1;
    }

    /// Clears the window histograms (the cumulative ones keep counting).
    pub fn reset_window(&mut self) {
        for h in &mut self.hist[3..] {
            h.reset();
        }
        for c in &mut self.cached[3..] {
            *c = Percentiles::default();
        }
        self.window_ticks = 0;
    }

    /// Recomputes the percentiles of one histogram (round robin), so the cost of a refresh is
    /// spread over six ticks instead of landing on one.
    pub fn refresh_one(&mut self) {
        let i = self.next_refresh;
        self.cached[i] = Percentiles::of(&self.hist[i]);
        self.next_refresh = (i + 1) % 6;
    }

    /// Recomputes all percentiles now (off the hot path: at shutdown or in tests).
    pub fn refresh_all(&mut self) {
        for i in 0..6 {
            self.cached[i] = Percentiles::of(&self.hist[i]);
        }
    }

    /// Writes counters and the cached percentiles into `shared`.
    pub fn publish(&self, c: &Counters, shared: &SharedStats) {
        shared.begin();
        shared.state.store(c.state.code(), Ordering::Relaxed);
        shared.run_id.store(c.run_id, Ordering::Relaxed);
        shared
            .ticks_executed
            .store(c.ticks_executed, Ordering::Relaxed);
        shared
            .ticks_skipped
            .store(c.ticks_skipped, Ordering::Relaxed);
        shared
            .periods_elapsed
            .store(c.periods_elapsed, Ordering::Relaxed);
        shared.overruns.store(c.overruns, Ordering::Relaxed);
        shared.commands.store(c.commands, Ordering::Relaxed);
        shared
            .events_dropped
            .store(c.events_dropped, Ordering::Relaxed);
        shared
            .sim_time_bits
            .store(c.sim_time.to_bits(), Ordering::Relaxed);
        shared
            .window_ticks
            .store(self.window_ticks, Ordering::Relaxed);
        shared
            .holding_still
            .store(c.holding_still, Ordering::Relaxed);
        for (a, p) in shared.hist.iter().zip(self.cached.iter()) {
            a.store(p);
        }
        shared.end();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_and_window_reset() {
        let mut s = LoopStats::new().expect("histograms");
        for i in 1..=1000u64 {
            s.record(i * 1000, 2000, Some(1_000_000));
        }
        s.refresh_all();
        let shared = SharedStats::new();
        s.publish(
            &Counters {
                ticks_executed: 1000,
                ticks_skipped: 3,
                periods_elapsed: 1003,
                ..Default::default()
            },
            &shared,
        );
        let snap = shared.snapshot();
        assert_eq!(snap.periods_elapsed, 1003);
        assert_eq!(snap.cumulative.wakeup_lateness.count, 1000);
        let p50 = snap.cumulative.wakeup_lateness.p50_ns as f64;
        assert!((p50 - 500_000.0).abs() / 500_000.0 < 0.01, "p50 {p50}");
        assert!(snap.cumulative.wakeup_lateness.max_ns >= 999_000);
        assert_eq!(snap.window.compute.count, 1000);
        s.reset_window();
        s.record(5, 5, None);
        s.refresh_all();
        s.publish(&Counters::default(), &shared);
        let snap = shared.snapshot();
        assert_eq!(snap.window.compute.count, 1);
        assert_eq!(snap.cumulative.compute.count, 1001);
        assert_eq!(snap.window_ticks, 1);
    }

    #[test]
    fn saturates_instead_of_failing() {
        let mut s = LoopStats::new().expect("histograms");
        s.record(u64::MAX, 0, Some(u64::MAX));
        s.refresh_all();
        assert!(s.cached[0].max_ns >= HIST_MAX_NS / 2);
    }
}
