//! The loop in both clocks: determinism, overrun bookkeeping, stats, stop and e-stop.

mod common;

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use common::*;
use mimic_daemon::protocol::{RtCommand, RtEvent, RunResult};
use mimic_daemon::rt::clock::now_ns;
use mimic_daemon::rt::telemetry::{TelemetrySample, TelemetrySink};
use mimic_daemon::rt::{spawn, Clock, RtConfig};
use mimic_shm_schema::ExecState;
use mimic_sim::{panda, scene_path};

fn run_to_end(
    h: &mimic_daemon::rt::RtHandle,
    plan: Box<mimic_daemon::feasibility::CheckedPlan>,
) -> RunResult {
    h.send(RtCommand::Run(plan)).expect("queue");
    match wait_for(h, Duration::from_secs(60), |e| {
        matches!(e, RtEvent::Finished(_))
    }) {
        RtEvent::Finished(r) => r,
        _ => unreachable!(),
    }
}

#[test]
fn same_plan_gives_identical_telemetry_in_both_clocks() {
    let (plan, _) = checked(lasa_plan(1, "CShape", 0.06, SHEET, 1.5));

    let (fast, _) = start(Clock::Fast, 1);
    let a = run_to_end(&fast, plan.clone());
    // Let the arm idle for a while: history must not leak into the next run.
    std::thread::sleep(Duration::from_millis(50));
    let mut again = plan.clone();
    again.set_run_id(2);
    let b = run_to_end(&fast, again);
    fast.shutdown().expect("shutdown");

    let (rt, _) = start(Clock::Realtime, 1);
    let c = run_to_end(&rt, plan.clone());
    rt.shutdown().expect("shutdown");

    eprintln!(
        "hash {} (fast) {} (fast again) {} (realtime)",
        a.hash_hex(),
        b.hash_hex(),
        c.hash_hex()
    );
    assert_eq!(a.ticks, 1500);
    assert_eq!(a.telemetry_hash, b.telemetry_hash, "repeated run differs");
    assert_eq!(
        a.telemetry_hash, c.telemetry_hash,
        "realtime differs from fast"
    );
    assert_eq!(a.tracking_rms_m.to_bits(), c.tracking_rms_m.to_bits());
    assert_eq!(a.final_tcp, c.final_tcp);

    // The hash is sensitive: a slightly different duration changes it.
    let (mut slower, _) = checked(lasa_plan(3, "CShape", 0.06, SHEET, 1.501));
    slower.set_run_id(3);
    let (fast, _) = start(Clock::Fast, 1);
    let d = run_to_end(&fast, slower);
    fast.shutdown().expect("shutdown");
    assert_ne!(a.telemetry_hash, d.telemetry_hash);
}

/// A sink that is sometimes slow (3 ms every 250 ticks), forcing overruns and skipped periods.
struct SlowSink(Arc<AtomicU64>);
impl TelemetrySink for SlowSink {
    fn publish(&mut self, s: &TelemetrySample) {
        self.0.store(s.tick, Ordering::Relaxed);
        if s.tick % 250 == 249 {
            let until = now_ns() + 3_000_000;
            while now_ns() < until {
                std::hint::spin_loop();
            }
        }
    }
}

#[test]
fn realtime_bookkeeping_adds_up() {
    let mut cfg = RtConfig::new(scene_path("digits").expect("scene"));
    cfg.clock = Clock::Realtime;
    cfg.max_catchup_ticks = 1;
    let last = Arc::new(AtomicU64::new(0));
    let l2 = last.clone();
    let t0 = Instant::now();
    let h = spawn(
        cfg,
        Box::new(move || Box::new(SlowSink(l2)) as Box<dyn TelemetrySink>),
    )
    .expect("spawn");
    std::thread::sleep(Duration::from_millis(1000));
    h.send(RtCommand::ResetWindow).expect("queue");
    std::thread::sleep(Duration::from_millis(1000));
    let live = h.stats.snapshot();
    let stats = h.stats.clone();
    h.shutdown().expect("shutdown");
    let wall = t0.elapsed().as_secs_f64();
    let s = stats.snapshot();
    eprintln!("{s:#?}");
    assert_eq!(s.state, ExecState::Terminated);
    assert_eq!(s.ticks_executed + s.ticks_skipped, s.periods_elapsed);
    assert_eq!(
        live.ticks_executed + live.ticks_skipped,
        live.periods_elapsed
    );
    assert!(
        s.ticks_skipped > 0 && s.overruns > 0,
        "the slow sink must force skips"
    );
    assert!(s.ticks_executed > 100);
    // Deadlines follow the wall clock (skipping keeps them from falling behind).
    assert!((s.periods_elapsed as f64) < wall * 1000.0 + 50.0);
    assert_eq!(last.load(Ordering::Relaxed) + 1, s.ticks_executed);
    // Simulated time advanced exactly one step per executed tick.
    assert!((s.sim_time - s.ticks_executed as f64 * 0.001).abs() < 1e-9);
    for p in [
        s.cumulative.wakeup_lateness,
        s.cumulative.compute,
        s.cumulative.period,
    ] {
        assert!(p.count > 0 && p.p50_ns > 0 && p.p99_ns >= p.p50_ns && p.max_ns >= p.p999_ns);
    }
    assert!(
        s.cumulative.period.max_ns >= 3_000_000,
        "the 3 ms stall shows in the period"
    );
    assert!(s.window.compute.count > 0 && s.window.compute.count < s.cumulative.compute.count);
    assert_eq!(s.commands, 2);
}

fn stop_mid_run(estop: bool) -> (usize, TelemetrySample) {
    let (plan, _) = checked(lasa_plan(7, "Angle", 0.08, SHEET, 4.0));
    let (h, tel) = start(Clock::Fast, 400_000);
    h.send(RtCommand::Run(plan)).expect("queue");
    wait_for(&h, Duration::from_secs(60), |e| {
        matches!(e, RtEvent::Executing { .. })
    });
    // Let it draw for a while (fast clock: tens of ms are hundreds of ticks).
    let t_exec = h.stats.snapshot().ticks_executed;
    while h.stats.snapshot().ticks_executed < t_exec + 1500 {
        std::thread::sleep(Duration::from_millis(1));
    }
    h.send(if estop {
        RtCommand::EStop
    } else {
        RtCommand::Stop
    })
    .expect("queue");
    let ev = wait_for(&h, Duration::from_secs(60), |e| {
        matches!(e, RtEvent::Stopped { .. })
    });
    assert_eq!(ev, RtEvent::Stopped { run_id: 7, estop });
    let t_stop = h.stats.snapshot().ticks_executed;
    while h.stats.snapshot().ticks_executed < t_stop + 500 {
        std::thread::sleep(Duration::from_millis(1));
    }
    h.shutdown().expect("shutdown");
    let samples = drain(&tel);
    let braking = if estop {
        ExecState::EStopping
    } else {
        ExecState::Stopping
    };
    let n_brake = samples.iter().filter(|s| s.state == braking).count();
    assert!(samples
        .iter()
        .all(|s| s.state != ExecState::Executing || s.phase < 0.9));
    for w in samples.windows(2) {
        // Commanded joint speeds stay within Franka's limits through the whole stop.
        for i in 0..7 {
            let v = (w[1].q_cmd[i] - w[0].q_cmd[i]).abs() / 0.001;
            assert!(v <= panda::QD_MAX[i] + 1e-6, "joint {i} at {v} rad/s");
        }
        assert!(within_limits(&w[1].q));
    }
    let last = *samples.last().expect("samples");
    assert_eq!(last.state, ExecState::Holding);
    assert!(
        last.qd.iter().all(|v| v.abs() < 1e-3),
        "not at rest: {:?}",
        last.qd
    );
    (n_brake, last)
}

#[test]
fn stop_and_estop_end_at_rest_and_estop_is_faster() {
    let (n_stop, _) = stop_mid_run(false);
    let (n_estop, _) = stop_mid_run(true);
    eprintln!("stop {n_stop} ticks, e-stop {n_estop} ticks");
    assert!(n_estop > 0 && n_stop > 0);
    assert!(n_estop < n_stop);
}

#[test]
fn busy_loop_rejects_a_second_run_and_stop_when_idle_is_acknowledged() {
    let (plan, _) = checked(lasa_plan(21, "Angle", 0.08, SHEET, 2.0));
    let (h, _) = start(Clock::Fast, 1);
    h.send(RtCommand::Stop).expect("queue");
    assert_eq!(
        wait_for(&h, Duration::from_secs(10), |e| matches!(
            e,
            RtEvent::Stopped { .. }
        )),
        RtEvent::Stopped {
            run_id: 0,
            estop: false
        }
    );
    h.send(RtCommand::Run(plan.clone())).expect("queue");
    let mut second = plan;
    second.set_run_id(22);
    h.send(RtCommand::Run(second)).expect("queue");
    let ev = wait_for(&h, Duration::from_secs(10), |e| {
        matches!(e, RtEvent::Rejected { .. })
    });
    assert!(matches!(ev, RtEvent::Rejected { run_id: 22, .. }), "{ev:?}");
    h.send(RtCommand::Gripper { width_m: 0.5 }).expect("queue");
    let ev = wait_for(&h, Duration::from_secs(10), |e| {
        matches!(e, RtEvent::Rejected { .. })
    });
    assert!(matches!(ev, RtEvent::Rejected { run_id: 0, .. }));
    let r = match wait_for(&h, Duration::from_secs(60), |e| {
        matches!(e, RtEvent::Finished(_))
    }) {
        RtEvent::Finished(r) => r,
        _ => unreachable!(),
    };
    assert_eq!(r.run_id, 21);
    h.shutdown().expect("shutdown");
}

#[test]
fn unreachable_linear_target_faults_and_the_loop_keeps_running() {
    use mimic_daemon::plan::LinearPlan;
    use mimic_daemon::protocol::FaultReason;
    let (h, tel) = start(Clock::Fast, 100_000);
    let far = LinearPlan {
        run_id: 9,
        target_pos: v3(1.6, 0.0, 0.3),
        target_quat: tool_down(),
        duration_s: 2.0,
    };
    h.send(RtCommand::Linear(Box::new(far))).expect("queue");
    let ev = wait_for(&h, Duration::from_secs(60), |e| {
        matches!(e, RtEvent::Faulted { .. })
    });
    let RtEvent::Faulted { run_id, reason } = ev else {
        unreachable!()
    };
    assert_eq!(run_id, 9);
    // Stretching toward the target, the arm nears its reach's singularity: either the joints
    // would have to move too fast for the guard, or the IK loses the target.
    assert!(
        matches!(reason, FaultReason::IkDiverged { residual_pos_m, .. } if residual_pos_m > 0.01)
            || matches!(reason, FaultReason::JointMotion(e) if e.value > e.limit),
        "{reason:?}"
    );
    eprintln!("fault: {reason}");
    // The loop brakes to a stop and accepts the next command.
    let back = LinearPlan {
        run_id: 10,
        target_pos: v3(0.4, 0.0, 0.3),
        ..far
    };
    let t0 = Instant::now();
    loop {
        if h.stats.snapshot().state == ExecState::Holding {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(30), "never came to rest");
        std::thread::sleep(Duration::from_millis(1));
    }
    h.send(RtCommand::Linear(Box::new(back))).expect("queue");
    let RtEvent::Finished(r) = wait_for(&h, Duration::from_secs(60), |e| {
        matches!(e, RtEvent::Finished(_))
    }) else {
        unreachable!()
    };
    assert_eq!(r.run_id, 10);
    h.shutdown().expect("shutdown");
    let samples = drain(&tel);
    assert!(samples.iter().any(|s| s.state == ExecState::EStopping));
    assert!(samples
        .iter()
        .all(|s| within_limits(&s.q) && s.q.iter().all(|v| v.is_finite())));
}

#[test]
fn stop_during_a_fast_approach_brakes_within_the_limits() {
    let (plan, rep) = checked(lasa_plan(31, "Angle", 0.08, (0.45, 0.1), 2.0));
    let (h, tel) = start(Clock::Fast, 100_000);
    h.send(RtCommand::Run(plan)).expect("queue");
    wait_for(&h, Duration::from_secs(10), |e| {
        matches!(e, RtEvent::Started { .. })
    });
    let t = h.stats.snapshot().ticks_executed;
    while h.stats.snapshot().ticks_executed < t + 400 {
        std::thread::sleep(Duration::from_millis(1));
    }
    h.send(RtCommand::Stop).expect("queue");
    wait_for(&h, Duration::from_secs(10), |e| {
        matches!(e, RtEvent::Stopped { .. })
    });
    let t = h.stats.snapshot().ticks_executed;
    while h.stats.snapshot().ticks_executed < t + 300 {
        std::thread::sleep(Duration::from_millis(1));
    }
    h.shutdown().expect("shutdown");
    let s = drain(&tel);
    let stopping: Vec<_> = s
        .iter()
        .filter(|x| x.state == ExecState::Stopping)
        .collect();
    assert!(!stopping.is_empty());
    // The arm was moving when the stop began (so this really tests braking) …
    let v0 = (0..7).map(|i| stopping[0].qd[i].abs()).fold(0.0, f64::max);
    assert!(
        v0 > 0.05,
        "arm was not moving ({v0} rad/s); q_start {:?}",
        rep.q_start
    );
    // … and braking respects half of Franka's acceleration limits (the Stop profile).
    for w in s.windows(3) {
        if w[1].state != ExecState::Stopping {
            continue;
        }
        for i in 0..7 {
            let a = (w[2].q_cmd[i] - 2.0 * w[1].q_cmd[i] + w[0].q_cmd[i]) / 1e-6;
            assert!(
                a.abs() <= 0.5 * panda::QDD_MAX[i] * 1.05 + 0.5,
                "joint {i}: {a} rad/s²"
            );
        }
    }
    let last = s.last().expect("samples");
    assert_eq!(last.state, ExecState::Holding);
    assert!(last.qd.iter().all(|v| v.abs() < 1e-3));
    assert!(within_limits(&last.q));
}

#[test]
fn an_idle_fast_loop_paces_itself_and_holds_the_world_exactly_still_until_a_command() {
    let (h, tel) = start(Clock::Fast, 100_000);
    wait_still(&h);
    let a = h.stats.snapshot();
    std::thread::sleep(Duration::from_millis(200));
    let b = h.stats.snapshot();
    assert!(b.holding_still);
    // Paced at the model's rate, not free-running (which runs tens of thousands of ticks in
    // 200 ms here): a late wake-up only lowers the count.
    let idle_ticks = b.ticks_executed - a.ticks_executed;
    assert!(
        (1..=260).contains(&idle_ticks),
        "an idle fast loop ran {idle_ticks} ticks in 200 ms"
    );
    // One timestep of simulated time per held tick, as a step would advance it.
    assert!((b.sim_time - a.sim_time - idle_ticks as f64 * 1e-3).abs() < 1e-9);
    // A command wakes it: the gripper moves from the next tick on.
    h.send(RtCommand::Gripper { width_m: 0.02 }).expect("queue");
    wait_for(&h, Duration::from_secs(10), |e| {
        matches!(e, RtEvent::GripperCommanded { .. })
    });
    let woken = h.stats.snapshot().ticks_executed;
    while h.stats.snapshot().ticks_executed < woken + 60 {
        std::thread::sleep(Duration::from_millis(1));
    }
    h.shutdown().expect("shutdown");
    let s = drain(&tel);
    assert!(s.windows(2).all(|w| w[1].tick == w[0].tick + 1));
    // While held, nothing moved: the joints are bit-identical from tick to tick.
    let held: Vec<_> = s
        .iter()
        .filter(|x| x.tick >= a.ticks_executed && x.tick < b.ticks_executed)
        .collect();
    assert!(!held.is_empty());
    assert!(held
        .windows(2)
        .all(|w| w[0].q.map(f64::to_bits) == w[1].q.map(f64::to_bits)));
    let last = s.last().expect("samples");
    assert!(last.gripper_width < held[0].gripper_width - 1e-3);
}

#[test]
fn what_a_sequence_of_commands_simulates_does_not_depend_on_the_pauses_between_them() {
    use mimic_daemon::plan::LinearPlan;
    // The same commands, once sent as soon as the loop rests and once after pauses of 0.3 s:
    // the same motion (telemetry hash, final pose); only the tick counter and simulated time
    // record the pauses.
    let session = |pause: Duration| {
        let (h, _) = start(Clock::Fast, 1);
        wait_still(&h);
        std::thread::sleep(pause);
        h.send(RtCommand::Gripper { width_m: 0.03 }).expect("queue");
        wait_for(&h, Duration::from_secs(10), |e| {
            matches!(e, RtEvent::GripperCommanded { .. })
        });
        wait_still(&h);
        std::thread::sleep(pause);
        h.send(RtCommand::Linear(Box::new(LinearPlan {
            run_id: 60,
            target_pos: v3(0.45, 0.05, 0.1),
            target_quat: tool_down(),
            duration_s: 2.0,
        })))
        .expect("queue");
        let RtEvent::Started { tick, .. } = wait_for(&h, Duration::from_secs(60), |e| {
            matches!(e, RtEvent::Started { .. })
        }) else {
            unreachable!()
        };
        let RtEvent::Finished(r) = wait_for(&h, Duration::from_secs(60), |e| {
            matches!(e, RtEvent::Finished(_))
        }) else {
            unreachable!()
        };
        h.shutdown().expect("shutdown");
        (tick, r.telemetry_hash, r.final_tcp.map(f64::to_bits))
    };
    let quick = session(Duration::ZERO);
    let paused = session(Duration::from_millis(300));
    eprintln!("started at tick {} / {}", quick.0, paused.0);
    assert!(paused.0 > quick.0 + 300, "the pauses were not held at rest");
    assert_eq!((quick.1, quick.2), (paused.1, paused.2));
}
