//! The real-time thread: one loop at 1 kHz that owns MuJoCo.
//!
//! [`spawn`] starts the thread once. Everything it touches (model, data, IK buffers, Ruckig,
//! histograms, the telemetry sink) is allocated before the first tick; afterwards the loop
//! neither allocates nor frees, takes no locks and does no blocking I/O. Commands arrive on a
//! lock-free [`ArrayQueue`], events leave on another; consumed plan boxes go back through
//! [`RtHandle::retired`] so the supervisor frees them (the messages: [`crate::protocol`]).
//!
//! Emergency stops do not queue: every tick reads the e-stop line
//! ([`mimic_shm_schema::estop`]), a counter in shared memory that any process of the domain
//! (and the supervisor) may bump, and brakes in the same tick when it changed, before any
//! queued command; after that tick it acknowledges on the line.
//!
//! # Timing and the overrun policy
//! Tick k has the absolute deadline `t0 + k·period` on CLOCK_MONOTONIC; the thread sleeps with
//! `clock_nanosleep(TIMER_ABSTIME)` until `deadline − spin`, then spins (hybrid wait,
//! [`RtConfig::spin_ns`]). Simulated time advances exactly one `mj_step` (1 ms) per executed
//! tick, whatever the wall clock does.
//!
//! When a tick ends after the next deadline the loop is late (an *overrun*). It then runs up to
//! [`RtConfig::max_catchup_ticks`] ticks back to back to catch up; if it is still behind, it
//! *skips* every period whose deadline has already passed (advances the deadline) and counts
//! them. So `ticks_executed + ticks_skipped == periods_elapsed`, exactly. Skipped periods are
//! never simulated: the simulation runs slower than the wall clock instead of jumping.
//!
//! [`Clock::Fast`] never sleeps while there is something to simulate (free-running, for tests
//! and batch runs) and produces the same simulation, tick by tick, as [`Clock::Realtime`].
//!
//! # A world at rest
//! Once the arm has been held at rest ([`Executor::is_resting`]) and every degree of freedom
//! has been slower than [`RtConfig::rest_speed`] for [`RtConfig::still_ticks`] ticks with no
//! command, nothing in the simulation can change any more, and the loop holds it without
//! stepping MuJoCo ([`Executor::hold`]) until the next command. Each tick then costs a fraction
//! of a step: telemetry and counters go on, simulated time advances by one timestep per tick as
//! a step would advance it, and the state stays exactly as it was. Both clocks tick at the
//! model's rate while they hold a world at rest: [`Clock::Fast`] runs free only while there is
//! something to simulate, then paces itself like [`Clock::Realtime`]. So an idle daemon costs
//! little with either clock, and since nothing is simulated while it waits, what a sequence of
//! commands does (every run's telemetry hash, every final pose, where every object lies) does
//! not depend on how long a client paused between them once the world had come to rest; only
//! the tick counter and simulated time record the pause. A command is seen on the next tick,
//! within one period, as in motion. While the arm rests, the realtime wait does not spin
//! ([`RtConfig::spin_ns`] hides wake-up lateness, which matters only for motions).

pub mod actuation;
pub mod clock;
pub mod executor;
pub mod objects;
pub mod recorder;
pub mod stats;
pub mod telemetry;

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

use crossbeam::queue::ArrayQueue;
use mimic_shm_schema::estop::{EStopAck, EStopLine, EStopSegment};
use mimic_shm_schema::ExecState;
use mimic_sim::panda::{self, Arm};
use mimic_sim::scene::{Workspace, TABLE_WORKSPACE};
use mimic_sim::{forward, Data, Model};

use crate::ik::IkConfig;
use crate::protocol::{Outbox, Retired, RtCommand, RtEvent, TickInfo};
use crate::rt::clock::{gettid, now_ns, setup_rt_thread, sleep_until, RtSetupReport};
use crate::rt::executor::{Executor, ExecutorConfig};
use crate::rt::stats::{Counters, LoopStats, SharedStats};
use crate::rt::telemetry::{TelemetrySample, TelemetrySink};

/// How the loop paces itself.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Clock {
    /// Paced at the model's timestep (1 kHz) on CLOCK_MONOTONIC.
    #[default]
    Realtime,
    /// Free-running: no sleeping; same simulation, as fast as the CPU allows.
    Fast,
}

/// Configuration of the real-time thread.
#[derive(Clone, Debug, PartialEq)]
pub struct RtConfig {
    /// MuJoCo scene to load (see `mimic_sim::scene_path`).
    pub scene: PathBuf,
    /// Pacing.
    pub clock: Clock,
    /// SCHED_FIFO priority (1–99) to request; `None` keeps normal scheduling.
    pub rt_priority: Option<i32>,
    /// CPU to pin the thread to.
    pub cpu: Option<usize>,
    /// Lock all memory (`mlockall(MCL_CURRENT | MCL_FUTURE)`) before the first tick. This is
    /// process-wide: it also locks the supervisor's and the IPC buffers.
    pub lock_memory: bool,
    /// Ticks run back to back when late before periods are skipped (see the module docs).
    pub max_catchup_ticks: u32,
    /// Final part of each wait spent spinning instead of sleeping, ns (0 = pure sleep).
    pub spin_ns: u64,
    /// Commands read per tick at most.
    pub commands_per_tick: usize,
    /// Capacity of the command, event and retired queues.
    pub queue_capacity: usize,
    /// Ticks between snapshots written to [`SharedStats`].
    pub stats_every_ticks: u32,
    /// Ticks the world must stay at rest before the loop holds it without stepping (see the
    /// module docs; 0 never holds).
    pub still_ticks: u32,
    /// Speed below which a degree of freedom counts as at rest, rad/s or m/s.
    pub rest_speed: f64,
    /// Keyframe the arm starts in (`None`: the model's default qpos).
    pub start_keyframe: Option<String>,
    /// IK tuning.
    pub ik: IkConfig,
    /// Executor tuning.
    pub executor: ExecutorConfig,
    /// The box the TCP must stay in (the scene's, `mimic_sim::scene::workspace_of`, unless the
    /// configuration says otherwise).
    pub workspace: Workspace,
}

impl RtConfig {
    /// Defaults for `scene`: realtime clock, no RT privileges requested, catch up 10 ticks,
    /// 50 µs spin, 8 commands per tick, queues of 64, stats every 10 ticks, a world still for 1 s
    /// (every speed below 0.1 mm/s or 0.1 mrad/s) held, start at `home`, the table's workspace.
    pub fn new(scene: impl Into<PathBuf>) -> RtConfig {
        RtConfig {
            scene: scene.into(),
            clock: Clock::Realtime,
            rt_priority: None,
            cpu: None,
            lock_memory: false,
            max_catchup_ticks: 10,
            spin_ns: 50_000,
            commands_per_tick: 8,
            queue_capacity: 64,
            stats_every_ticks: 10,
            still_ticks: 1000,
            rest_speed: 1e-4,
            start_keyframe: Some(panda::HOME_KEY.to_string()),
            ik: IkConfig::default(),
            executor: ExecutorConfig::default(),
            workspace: TABLE_WORKSPACE,
        }
    }
}

/// Errors starting the loop.
#[derive(Debug, thiserror::Error)]
pub enum RtError {
    /// The scene or robot model is unusable.
    #[error("model: {0}")]
    Model(String),
    /// A configuration value is out of range.
    #[error("invalid real-time configuration: {0}")]
    Config(String),
    /// The OS refused to create the thread.
    #[error("could not start the real-time thread: {0}")]
    Thread(String),
    /// The thread panicked (a bug).
    #[error("the real-time thread panicked")]
    Panicked,
}

/// The supervisor's side of the loop.
#[derive(Debug)]
pub struct RtHandle {
    /// Commands to the loop (push; the loop reads at most `commands_per_tick` per tick).
    pub commands: Arc<ArrayQueue<RtCommand>>,
    /// Events from the loop (poll).
    pub events: Arc<ArrayQueue<RtEvent>>,
    /// Consumed plans to free here, off the real-time thread (see [`RtHandle::reclaim`]).
    pub retired: Arc<ArrayQueue<Retired>>,
    /// Loop statistics.
    pub stats: Arc<SharedStats>,
    /// The e-stop line the loop reads every tick.
    pub estop: Arc<EStopSegment>,
    /// What the OS granted (priority, memory lock, pinning) and warnings for what it refused.
    pub setup: RtSetupReport,
    join: Option<JoinHandle<()>>,
}

impl RtHandle {
    /// Queues a command; gives it back when the queue is full.
    pub fn send(&self, cmd: RtCommand) -> Result<(), RtCommand> {
        self.commands.push(cmd)
    }

    /// Emergency stop on the e-stop line: the loop brakes in its next tick, ahead of every
    /// queued command. Returns the request number ([`EStopLine::ack_of`] tells when it acted).
    pub fn request_estop(&self) -> u64 {
        self.estop.line().request()
    }

    /// Next event, if any (never blocks).
    pub fn poll_event(&self) -> Option<RtEvent> {
        self.events.pop()
    }

    /// Frees every retired plan box; returns how many. Call it from the supervisor loop.
    pub fn reclaim(&self) -> usize {
        let mut n = 0;
        while let Some(r) = self.retired.pop() {
            drop(r);
            n += 1;
        }
        n
    }

    /// Whether the thread is still running.
    pub fn is_running(&self) -> bool {
        self.join.as_ref().is_some_and(|j| !j.is_finished())
    }

    /// Asks the loop to end and waits for it.
    pub fn shutdown(mut self) -> Result<(), RtError> {
        self.stop_and_join()
    }

    fn stop_and_join(&mut self) -> Result<(), RtError> {
        if let Some(j) = self.join.take() {
            // If the queue is full, keep trying: the loop drains it every tick.
            let mut cmd = RtCommand::Shutdown;
            while let Err(c) = self.commands.push(cmd) {
                if j.is_finished() {
                    break;
                }
                cmd = c;
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
            j.join().map_err(|_| RtError::Panicked)?;
            self.reclaim();
        }
        Ok(())
    }
}

impl Drop for RtHandle {
    fn drop(&mut self) {
        let _ = self.stop_and_join();
    }
}

/// Starts the real-time thread with an e-stop line private to this process.
///
/// `make_sink` runs inside the thread before the first tick (IPC ports need not be `Send`).
/// Returns once the model is loaded and everything is allocated, or the reason it failed.
pub fn spawn(
    config: RtConfig,
    make_sink: Box<dyn FnOnce() -> Box<dyn TelemetrySink> + Send>,
) -> Result<RtHandle, RtError> {
    spawn_with_estop(config, make_sink, Arc::new(EStopSegment::private()))
}

/// [`spawn`], reading e-stops from `estop` (the daemon's shared line).
pub fn spawn_with_estop(
    config: RtConfig,
    make_sink: Box<dyn FnOnce() -> Box<dyn TelemetrySink> + Send>,
    estop: Arc<EStopSegment>,
) -> Result<RtHandle, RtError> {
    if config.queue_capacity == 0 || config.commands_per_tick == 0 || config.stats_every_ticks == 0
    {
        return Err(RtError::Config(
            "queue_capacity, commands_per_tick and stats_every_ticks must be at least 1".into(),
        ));
    }
    if let Some(p) = config.rt_priority {
        if !(1..=99).contains(&p) {
            return Err(RtError::Config(format!(
                "rt_priority {p} is outside 1..=99"
            )));
        }
    }
    let commands = Arc::new(ArrayQueue::new(config.queue_capacity));
    let events = Arc::new(ArrayQueue::new(config.queue_capacity.max(16)));
    let retired = Arc::new(ArrayQueue::new(config.queue_capacity + 8));
    let stats = Arc::new(SharedStats::new());
    let (init_tx, init_rx) = std::sync::mpsc::sync_channel::<Result<RtSetupReport, RtError>>(1);
    let entered = Arc::new(AtomicBool::new(false));

    let th = {
        let (commands, events, retired, stats, entered, line) = (
            commands.clone(),
            events.clone(),
            retired.clone(),
            stats.clone(),
            entered.clone(),
            estop.clone(),
        );
        std::thread::Builder::new()
            .name("mimic-rt".into())
            .spawn(move || {
                let ready = init(&config, make_sink);
                match ready {
                    Ok((report, mut state)) => {
                        stats.set_tid(gettid());
                        let _ = init_tx.send(Ok(report));
                        drop(init_tx);
                        entered.store(true, Ordering::Release);
                        state.run(&config, &commands, &events, &retired, &stats, line.line());
                    }
                    Err(e) => {
                        let _ = init_tx.send(Err(e));
                    }
                }
            })
            .map_err(|e| RtError::Thread(e.to_string()))?
    };
    let report = match init_rx.recv() {
        Ok(Ok(r)) => r,
        Ok(Err(e)) => {
            let _ = th.join();
            return Err(e);
        }
        Err(_) => {
            let _ = th.join();
            return Err(RtError::Panicked);
        }
    };
    // Wait until the thread has released its init resources and entered the loop, so anything
    // allocated on it from now on is the loop's doing (the allocation test relies on this).
    while !entered.load(Ordering::Acquire) {
        std::thread::yield_now();
    }
    Ok(RtHandle {
        commands,
        events,
        retired,
        stats,
        estop,
        setup: report,
        join: Some(th),
    })
}

/// Everything the loop owns, built before the first tick.
struct LoopState {
    m: Model,
    d: Data,
    scratch: Data,
    exec: Executor,
    stats: LoopStats,
    sink: Box<dyn TelemetrySink>,
    pending: [Option<Retired>; 4],
}

fn init(
    cfg: &RtConfig,
    make_sink: Box<dyn FnOnce() -> Box<dyn TelemetrySink> + Send>,
) -> Result<(RtSetupReport, LoopState), RtError> {
    let model_err = |e: &dyn std::fmt::Display| RtError::Model(e.to_string());
    let m = Model::from_xml(&cfg.scene).map_err(|e| model_err(&e))?;
    let mut d = Data::new(&m).map_err(|e| model_err(&e))?;
    let mut scratch = Data::new(&m).map_err(|e| model_err(&e))?;
    if let Some(k) = &cfg.start_keyframe {
        d.reset_keyframe(&m, k).map_err(|e| model_err(&e))?;
    }
    forward(&m, &mut d).map_err(|e| model_err(&e))?;
    scratch.qpos_mut().copy_from_slice(d.qpos());
    // The robot is bound once; the executor (and its IK and limits) share this binding.
    let arm = Arm::new(&m).map_err(|e| model_err(&e))?;
    let exec = Executor::new(&m, &d, &arm, cfg.executor, cfg.ik, cfg.workspace)
        .map_err(|e| model_err(&e))?;
    let stats = LoopStats::new().map_err(|e| RtError::Config(format!("histograms: {e:?}")))?;
    let sink = make_sink();
    // RT settings last: mlockall then also locks what was just allocated.
    let report = setup_rt_thread(cfg.rt_priority, cfg.lock_memory, cfg.cpu);
    Ok((
        report,
        LoopState {
            m,
            d,
            scratch,
            exec,
            stats,
            sink,
            pending: [None, None, None, None],
        },
    ))
}

impl LoopState {
    fn run(
        &mut self,
        cfg: &RtConfig,
        commands: &ArrayQueue<RtCommand>,
        events: &ArrayQueue<RtEvent>,
        retired: &ArrayQueue<Retired>,
        shared: &SharedStats,
        estop: &EStopLine,
    ) {
        let period = (self.m.timestep() * 1e9).round().max(1.0) as u64;
        let realtime = cfg.clock == Clock::Realtime;
        let mut executed: u64 = 0;
        let mut skipped: u64 = 0;
        let mut overruns: u64 = 0;
        let mut n_commands: u64 = 0;
        let mut events_dropped: u64 = 0;
        let mut catchup: u32 = 0;
        let mut prev_wake: Option<u64> = None;
        let mut last_compute: u64 = 0;
        let mut sample = TelemetrySample::default();
        // Overrun event aggregation (at most one event per second of ticks).
        let (mut ov_pending, mut ov_skipped, mut ov_max_late, mut ov_last_event) =
            (0u64, 0u64, 0u64, 0u64);
        let t0 = now_ns();
        let mut deadline = t0;
        let mut shutdown = false;
        // The counters last published; the loop always publishes on its final (shutdown) tick.
        let mut last = Counters::default();
        // E-stop requests acted on so far (the line starts at 0: a request made while the loop
        // was starting is acted on in the first tick).
        let mut estops_seen: u64 = 0;
        // Consecutive ticks with the arm held, everything still and no command.
        let mut still: u32 = 0;
        // The fast clock paces itself while it holds a world at rest (see the module docs).
        let mut paced = false;
        // The counters as they stand (a macro: they are the loop's locals).
        macro_rules! counters {
            ($events_dropped:expr) => {
                Counters {
                    state: self.exec.state(),
                    run_id: self.exec.run_id(),
                    ticks_executed: executed,
                    ticks_skipped: skipped,
                    periods_elapsed: if realtime {
                        (deadline - t0) / period
                    } else {
                        executed
                    },
                    overruns,
                    commands: n_commands,
                    events_dropped: $events_dropped,
                    sim_time: self.d.time(),
                    holding_still: cfg.still_ticks > 0 && still >= cfg.still_ticks,
                }
            };
        }

        while !shutdown {
            let holding_still = cfg.still_ticks > 0 && still >= cfg.still_ticks;
            let wake = if realtime {
                let spin = if self.exec.is_resting() {
                    0
                } else {
                    cfg.spin_ns
                };
                sleep_until(deadline, spin)
            } else if holding_still && commands.is_empty() {
                if !paced {
                    // From free-running to one tick per period, starting now.
                    paced = true;
                    deadline = now_ns();
                    prev_wake = None;
                }
                sleep_until(deadline, 0)
            } else {
                if paced {
                    paced = false;
                    prev_wake = None;
                }
                now_ns()
            };
            let lateness = if realtime {
                wake.saturating_sub(deadline)
            } else {
                0
            };
            let info = TickInfo {
                tick: executed,
                overruns,
                wakeup_lateness_ns: lateness as i64,
                compute_ns: last_compute,
            };
            let mut reset_window = false;
            let commands_before = n_commands;
            {
                let mut out = Outbox {
                    events,
                    retired,
                    pending: &mut self.pending,
                    events_dropped: &mut events_dropped,
                };
                out.flush();
                // The e-stop line first: it overtakes every queued command.
                let estop_requested = estop.requested();
                let estop_now = estop_requested != estops_seen;
                let state_before = self.exec.state();
                if estop_now {
                    estops_seen = estop_requested;
                    self.exec.command(RtCommand::EStop, &info, &mut out);
                }
                for _ in 0..cfg.commands_per_tick {
                    let Some(cmd) = commands.pop() else { break };
                    if holding_still && n_commands == commands_before {
                        // Woken: say so before the command's events can be seen.
                        still = 0;
                        last = counters!(*out.events_dropped);
                        self.stats.publish(&last, shared);
                    }
                    n_commands += 1;
                    if matches!(cmd, RtCommand::ResetWindow) {
                        reset_window = true;
                    }
                    if self.exec.command(cmd, &info, &mut out) {
                        shutdown = true;
                    }
                }
                if reset_window {
                    self.stats.reset_window();
                }
                let commanded = n_commands != commands_before || estop_now;
                if holding_still && !commanded {
                    self.exec.hold(&self.m, &mut self.d, &info, &mut sample);
                } else {
                    self.exec.tick(
                        &self.m,
                        &mut self.d,
                        &mut self.scratch,
                        &info,
                        &mut out,
                        &mut sample,
                    );
                }
                let at_rest = self.exec.is_resting()
                    && self.d.qvel().iter().all(|v| v.abs() <= cfg.rest_speed);
                still = if at_rest && !commanded {
                    still.saturating_add(1)
                } else {
                    0
                };
                self.sink.publish(&sample);
                if estop_now {
                    estop.acknowledge(
                        estops_seen,
                        EStopAck {
                            tick: executed,
                            stamp_ns: now_ns(),
                            state_before: state_before.code(),
                            state: self.exec.state().code(),
                            run_id: self.exec.run_id(),
                        },
                    );
                }
            }
            executed += 1;
            let end = now_ns();
            last_compute = end.saturating_sub(wake);
            self.stats.record(
                lateness,
                last_compute,
                prev_wake.map(|p| wake.saturating_sub(p)),
            );
            prev_wake = Some(wake);

            deadline += period;
            if realtime && end >= deadline {
                overruns += 1;
                ov_pending += 1;
                ov_max_late = ov_max_late.max(end - deadline);
                if catchup < cfg.max_catchup_ticks {
                    catchup += 1;
                } else {
                    // Skip every period whose deadline has already passed.
                    let behind = (end - deadline) / period + 1;
                    skipped += behind;
                    ov_skipped += behind;
                    deadline += behind * period;
                    catchup = 0;
                }
            } else {
                catchup = 0;
            }
            if ov_pending > 0 && executed >= ov_last_event + 1000 {
                let e = RtEvent::Overrun {
                    tick: executed - 1,
                    overruns: ov_pending,
                    skipped: ov_skipped,
                    max_late_ns: ov_max_late,
                };
                if events.push(e).is_err() {
                    events_dropped += 1;
                }
                (ov_pending, ov_skipped, ov_max_late, ov_last_event) = (0, 0, 0, executed);
            }

            // Refresh one histogram's percentiles every 16 ticks: each one every ~0.1 s.
            if executed.is_multiple_of(16) {
                self.stats.refresh_one();
            }
            if executed.is_multiple_of(cfg.stats_every_ticks as u64) || shutdown {
                last = counters!(events_dropped);
                self.stats.publish(&last, shared);
            }
        }

        // Off the hot path from here on.
        let mut out = Outbox {
            events,
            retired,
            pending: &mut self.pending,
            events_dropped: &mut events_dropped,
        };
        self.exec.terminate(&mut out);
        out.flush();
        self.stats.refresh_all();
        // The shutdown tick published `last`; terminating changes the state, may drop events.
        let c = Counters {
            state: ExecState::Terminated,
            run_id: self.exec.run_id(),
            events_dropped,
            ..last
        };
        self.stats.publish(&c, shared);
    }
}
