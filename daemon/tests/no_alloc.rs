//! The real-time thread neither allocates nor frees after it has started.
//!
//! A counting global allocator records every alloc/realloc/dealloc made on the RT thread
//! (identified by its Linux thread id, published in `SharedStats`). The test then drives the
//! loop through every state: approach, execute, finish, linear move, gripper, stop, e-stop,
//! rejected commands, window resets, changes of a running skill (a retarget's switch and blend,
//! a speed ramp, a late change and one for another run, both refused), and a world at rest held
//! still (the fast clock asleep, the realtime clock ticking without steps) and woken by a
//! command.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicI32, AtomicU64, Ordering};
use std::time::Duration;

use common::*;
use mimic_daemon::feasibility::{check_change, Change, CheckedChange, Course};
use mimic_daemon::plan::LinearPlan;
use mimic_daemon::protocol::{RtCommand, RtEvent};
use mimic_daemon::rt::Clock;

static RT_TID: AtomicI32 = AtomicI32::new(-1);
static RT_ALLOCS: AtomicU64 = AtomicU64::new(0);
static RT_FREES: AtomicU64 = AtomicU64::new(0);

struct Counting;

fn on_rt() -> bool {
    let t = RT_TID.load(Ordering::Relaxed);
    // SAFETY: gettid has no preconditions.
    t > 0 && unsafe { libc::syscall(libc::SYS_gettid) as i32 } == t
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if on_rt() {
            RT_ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        System.alloc(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        if on_rt() {
            RT_FREES.fetch_add(1, Ordering::Relaxed);
        }
        System.dealloc(p, l)
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if on_rt() {
            RT_ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        System.realloc(p, l, n)
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn counts() -> (u64, u64) {
    (
        RT_ALLOCS.load(Ordering::Relaxed),
        RT_FREES.load(Ordering::Relaxed),
    )
}

/// `change` of the run following `course` at `at_tick`, checked (off the RT thread).
fn checked_change(course: &Course, change: Change, at_tick: u64) -> Box<CheckedChange> {
    let (m, mut d, arm) = digits_model();
    let (c, _) = check_change(
        &m,
        &mut d,
        &arm,
        course,
        change,
        at_tick,
        [7; 32],
        &digits_options(),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    Box::new(c)
}

#[test]
fn rt_thread_does_not_allocate_after_start() {
    let (plan, _) = checked(lasa_plan(1, "Angle", 0.08, SHEET, 1.0));
    let (h, _tel) = start(Clock::Fast, 1024);
    RT_TID.store(h.stats.rt_tid(), Ordering::SeqCst);
    assert!(h.stats.rt_tid() > 0);
    // The sink's queue fills up after 1024 samples; pushes then fail without allocating.

    // A full run, with a window reset and a rejected second run on the way.
    h.send(RtCommand::ResetWindow).expect("queue");
    h.send(RtCommand::Run(plan.clone())).expect("queue");
    h.send(RtCommand::Run(plan.clone())).expect("queue");
    wait_for(&h, Duration::from_secs(60), |e| {
        matches!(e, RtEvent::Finished(_))
    });

    // Gripper, a linear move, then stop mid-way; another run stopped by an e-stop.
    h.send(RtCommand::Gripper { width_m: 0.02 }).expect("queue");
    h.send(RtCommand::Gripper { width_m: 1.0 }).expect("queue");
    let lin = LinearPlan {
        run_id: 2,
        target_pos: v3(0.45, 0.05, 0.1),
        target_quat: tool_down(),
        duration_s: 1.0,
    };
    h.send(RtCommand::Linear(Box::new(lin))).expect("queue");
    wait_for(&h, Duration::from_secs(60), |e| {
        matches!(e, RtEvent::Finished(_))
    });
    h.send(RtCommand::Linear(Box::new(LinearPlan {
        target_pos: v3(0.5, 0.0, 0.2),
        ..lin
    })))
    .expect("queue");
    wait_for(&h, Duration::from_secs(60), |e| {
        matches!(e, RtEvent::Started { .. })
    });
    std::thread::sleep(Duration::from_millis(5));
    h.send(RtCommand::Stop).expect("queue");
    wait_for(&h, Duration::from_secs(60), |e| {
        matches!(e, RtEvent::Stopped { .. })
    });
    let mut p3 = plan.clone();
    p3.set_run_id(3);
    h.send(RtCommand::Run(p3)).expect("queue");
    wait_for(&h, Duration::from_secs(60), |e| {
        matches!(e, RtEvent::Executing { .. })
    });
    h.send(RtCommand::EStop).expect("queue");
    wait_for(&h, Duration::from_secs(60), |e| {
        matches!(e, RtEvent::Stopped { .. })
    });
    // And one stopped on the e-stop line (the path of `mimic estop`), acknowledged there.
    let mut p4 = plan;
    p4.set_run_id(4);
    h.send(RtCommand::Run(p4)).expect("queue");
    wait_for(&h, Duration::from_secs(60), |e| {
        matches!(e, RtEvent::Executing { .. })
    });
    let request = h.request_estop();
    wait_for(&h, Duration::from_secs(60), |e| {
        matches!(e, RtEvent::Stopped { estop: true, .. })
    });
    let ack = h
        .estop
        .line()
        .ack_of(request)
        .expect("the loop acknowledged the e-stop");
    assert_eq!(ack.run_id, 4);
    // A run (10 cm above the sheet) retargeted at tick 300 (switch and blend), then sped up at tick 600 (ramp), and a
    // change that reaches the loop after its tick (refused when it is due).
    let (p5, _) = checked(lasa_plan_at(5, "Angle", 0.08, SHEET, 0.1, 1.0));
    let mut course = Course::new((*p5).clone());
    let (target, _) = checked(lasa_plan_at(
        5,
        "Angle",
        0.08,
        (SHEET.0 + 0.002, SHEET.1),
        0.1,
        1.0,
    ));
    let retarget = checked_change(
        &course,
        Change::Retarget(Box::new(target.plan().clone())),
        300,
    );
    course.record(&retarget);
    let faster = checked_change(&course, Change::Speed(1.3), 600);
    course.record(&faster);
    let late = checked_change(&course, Change::Speed(0.8), 2);
    h.send(RtCommand::Run(p5.clone())).expect("queue");
    h.send(RtCommand::Change(retarget)).expect("queue");
    h.send(RtCommand::Change(faster)).expect("queue");
    h.send(RtCommand::Change(late)).expect("queue");
    let (mut changed, mut refused) = (0, 0);
    wait_for(&h, Duration::from_secs(60), |e| {
        changed += u32::from(matches!(e, RtEvent::Changed { .. }));
        refused += u32::from(matches!(e, RtEvent::Rejected { .. }));
        matches!(e, RtEvent::Finished(_))
    });
    assert_eq!(
        (changed, refused),
        (2, 1),
        "two changes applied, the late one refused"
    );
    // A change for a run that is not running.
    let stale = checked_change(&Course::new((*p5).clone()), Change::Speed(0.8), 100);
    h.send(RtCommand::Change(stale)).expect("queue");
    wait_for(&h, Duration::from_secs(60), |e| {
        matches!(e, RtEvent::Rejected { .. })
    });

    let ticks_before = h.stats.snapshot().ticks_executed;
    while h.stats.snapshot().ticks_executed < ticks_before + 2000 {
        std::thread::sleep(Duration::from_millis(1));
    }
    // At rest the fast loop holds the world still and sleeps until a command: the sleeping
    // path, a wake-up by a command, and falling asleep again.
    wait_still(&h);
    std::thread::sleep(Duration::from_millis(20));
    h.send(RtCommand::Gripper { width_m: 0.05 }).expect("queue");
    wait_for(&h, Duration::from_secs(60), |e| {
        matches!(e, RtEvent::GripperCommanded { .. })
    });
    wait_still(&h);

    let (allocs, frees) = counts();
    let ticks = h.stats.snapshot().ticks_executed;
    // Shutdown frees the loop's state on its own thread; that is after the loop, not in it.
    RT_TID.store(-1, Ordering::SeqCst);
    h.shutdown().expect("shutdown");
    eprintln!("{ticks} ticks: {allocs} allocations, {frees} frees on the RT thread");
    assert!(ticks > 3000);
    assert_eq!((allocs, frees), (0, 0));

    // The realtime loop at rest: holding the world still tick by tick, then woken by a command.
    let (h, _tel) = start(Clock::Realtime, 16);
    RT_TID.store(h.stats.rt_tid(), Ordering::SeqCst);
    wait_still(&h);
    let held = h.stats.snapshot().ticks_executed;
    while h.stats.snapshot().ticks_executed < held + 100 {
        std::thread::sleep(Duration::from_millis(1));
    }
    h.send(RtCommand::Gripper { width_m: 0.03 }).expect("queue");
    wait_for(&h, Duration::from_secs(60), |e| {
        matches!(e, RtEvent::GripperCommanded { .. })
    });
    let woke = h.stats.snapshot().ticks_executed;
    while h.stats.snapshot().ticks_executed < woke + 100 {
        std::thread::sleep(Duration::from_millis(1));
    }
    let (allocs, frees) = counts();
    RT_TID.store(-1, Ordering::SeqCst);
    h.shutdown().expect("shutdown");
    eprintln!("realtime at rest: {allocs} allocations, {frees} frees on the RT thread");
    assert_eq!((allocs, frees), (0, 0));

    // The detector itself works: allocating on a thread registered as "RT" is counted.
    let t = std::thread::spawn(|| {
        // SAFETY: gettid has no preconditions.
        RT_TID.store(
            unsafe { libc::syscall(libc::SYS_gettid) as i32 },
            Ordering::SeqCst,
        );
        let v: Vec<u8> = Vec::with_capacity(64);
        drop(std::hint::black_box(v));
        RT_TID.store(-1, Ordering::SeqCst);
    });
    t.join().expect("thread");
    assert!(counts().0 >= 1 && counts().1 >= 1);
}
