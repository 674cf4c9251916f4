//! Shared helpers of the real-time tests: LASA plans, a lock-free recording sink, event waits.
#![allow(dead_code)]

use std::sync::Arc;
use std::time::{Duration, Instant};

use crossbeam::queue::ArrayQueue;
use mimic_daemon::feasibility::{check, CheckedPlan, FeasibilityOptions, FeasibilityReport};
use mimic_daemon::ik::IkConfig;
use mimic_daemon::plan::Plan;
use mimic_daemon::protocol::RtEvent;
use mimic_daemon::rt::telemetry::{TelemetrySample, TelemetrySink};
use mimic_daemon::rt::{spawn, Clock, RtConfig, RtHandle};
use mimic_promp::{fit_weights, Basis, Demo, Evaluator};
use mimic_sim::panda::{self, Arm};
use mimic_sim::scene::DIGITS_WORKSPACE;
use mimic_sim::{scene_path, Data, Model};
use nalgebra::{DMatrix, UnitQuaternion, Vector3};

/// Path of a bundled LASA shape (`data/lasa`).
pub fn lasa_path(shape: &str) -> String {
    format!("{}/lasa/{shape}.csv", env!("MIMIC_DATA_DIR"))
}

/// Demo `demo` of a LASA shape as (x, y) in metres: scaled so its larger extent is `size_m`,
/// centred on `centre` (x, y) at height `z`.
pub fn lasa_xyz(shape: &str, demo: u32, size_m: f64, centre: (f64, f64), z: f64) -> Vec<[f64; 3]> {
    let demos = mimic_learn::io::read_lasa_csv(std::path::Path::new(&lasa_path(shape)))
        .expect("LASA csv (data/lasa)");
    let pts: Vec<[f64; 2]> = demos[demo as usize]
        .poses
        .iter()
        .flatten()
        .map(|p| [p.position.x, p.position.y])
        .collect();
    assert!(pts.len() > 100);
    let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
    for p in &pts {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let s = size_m / (hi[0] - lo[0]).max(hi[1] - lo[1]);
    let mid = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    pts.iter()
        .map(|p| {
            [
                centre.0 + s * (p[0] - mid[0]),
                centre.1 + s * (p[1] - mid[1]),
                z,
            ]
        })
        .collect()
}

/// The TCP orientation of `home` (tool pointing straight down, [`mimic_learn::io::TOOL_DOWN`]).
pub fn tool_down() -> UnitQuaternion<f64> {
    let q = mimic_learn::io::TOOL_DOWN;
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z))
}

/// A 3-D (position) plan fitted with 18 basis functions to a LASA demo, drawn 0.7 mm above
/// the table (the pen on the sheet).
pub fn lasa_plan(
    run_id: u64,
    shape: &str,
    size_m: f64,
    centre: (f64, f64),
    duration_s: f64,
) -> Plan {
    lasa_plan_at(run_id, shape, size_m, centre, 0.0007, duration_s)
}

/// [`lasa_plan`] at height `z`.
pub fn lasa_plan_at(
    run_id: u64,
    shape: &str,
    size_m: f64,
    centre: (f64, f64),
    z: f64,
    duration_s: f64,
) -> Plan {
    let pts = lasa_xyz(shape, 0, size_m, centre, z);
    let y = DMatrix::from_fn(pts.len(), 3, |r, c| pts[r][c]);
    let demo = Demo::uniform(y).expect("demo");
    let basis = Basis::new(18, 0.01).expect("basis");
    let w = fit_weights(&basis, &demo, 1e-6).expect("fit");
    let mut ev = Evaluator::empty();
    ev.configure(&basis, 3, w.as_slice()).expect("configure");
    Plan::new(run_id, shape, ev, duration_s, tool_down())
}

/// A 3-D plan of 64 basis functions of width 1e-6 whose x alternates between 0.50 and 0.55 m,
/// 10 cm above the sheet: a square wave whose steps are each resolved within about one tick at
/// 20 s (on average slow, abrupt where it steps).
pub fn abrupt_plan(duration_s: f64) -> Plan {
    let basis = Basis::new(64, 1e-6).expect("basis");
    let mut w = Vec::new();
    for d in 0..3 {
        for i in 0..64 {
            w.push(match d {
                0 if i % 2 == 0 => 0.50,
                0 => 0.55,
                1 => 0.0,
                _ => 0.1,
            });
        }
    }
    let mut ev = Evaluator::empty();
    ev.configure(&basis, 3, &w).expect("configure");
    Plan::new(6, "abrupt", ev, duration_s, tool_down())
}

/// Loads the digits scene and binds its arm, for off-loop checks.
pub fn digits_model() -> (Model, Data, Arm) {
    let m = Model::from_xml(scene_path("digits").expect("scene")).expect("model");
    let d = Data::new(&m).expect("data");
    let arm = Arm::new(&m).expect("arm");
    (m, d, arm)
}

/// The feasibility options of a daemon on the digits scene (its workspace, the loop's IK).
pub fn digits_options() -> FeasibilityOptions {
    FeasibilityOptions::with_loop(IkConfig::default(), DIGITS_WORKSPACE)
}

/// Feasibility-checks `plan` as a daemon on the digits scene would (panics when it is
/// infeasible).
pub fn checked(plan: Plan) -> (Box<CheckedPlan>, FeasibilityReport) {
    let (m, mut d, arm) = digits_model();
    let ok = check(&m, &mut d, &arm, plan, &digits_options()).unwrap_or_else(|e| panic!("{e}"));
    (Box::new(ok.plan), ok.report)
}

/// A sink that pushes every sample into a lock-free queue (drops when full; never allocates).
pub struct QueueSink(pub Arc<ArrayQueue<TelemetrySample>>);

impl TelemetrySink for QueueSink {
    fn publish(&mut self, s: &TelemetrySample) {
        let _ = self.0.push(*s);
    }
}

/// Starts a loop on the digits scene (with its workspace) and a recording sink of `capacity`
/// samples.
pub fn start(clock: Clock, capacity: usize) -> (RtHandle, Arc<ArrayQueue<TelemetrySample>>) {
    start_in("digits", clock, capacity)
}

/// [`start`] in `scene` ("digits", "place"), with that scene's workspace.
pub fn start_in(
    scene: &str,
    clock: Clock,
    capacity: usize,
) -> (RtHandle, Arc<ArrayQueue<TelemetrySample>>) {
    let mut cfg = RtConfig::new(scene_path(scene).expect("scene"));
    cfg.clock = clock;
    cfg.workspace = mimic_sim::scene::workspace_of(scene);
    let q = Arc::new(ArrayQueue::new(capacity.max(1)));
    let q2 = q.clone();
    let h = spawn(
        cfg,
        Box::new(move || Box::new(QueueSink(q2)) as Box<dyn TelemetrySink>),
    )
    .expect("spawn");
    (h, q)
}

/// Polls events until `pred` matches one (returned) or `timeout` passes (panics). Reclaims
/// retired plans meanwhile, as a supervisor would.
pub fn wait_for(
    h: &RtHandle,
    timeout: Duration,
    mut pred: impl FnMut(&RtEvent) -> bool,
) -> RtEvent {
    let t0 = Instant::now();
    loop {
        while let Some(e) = h.poll_event() {
            if pred(&e) {
                return e;
            }
            if let RtEvent::Faulted { reason, .. } = e {
                panic!("unexpected fault: {reason}");
            }
        }
        h.reclaim();
        assert!(t0.elapsed() < timeout, "timed out waiting for an event");
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Waits until the loop holds a world at rest without stepping it (at most 60 s), reclaiming
/// retired plans meanwhile.
pub fn wait_still(h: &RtHandle) {
    let t0 = Instant::now();
    while !h.stats.snapshot().holding_still {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the world never came to rest"
        );
        h.reclaim();
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// Samples currently in the queue, in order.
pub fn drain(q: &ArrayQueue<TelemetrySample>) -> Vec<TelemetrySample> {
    let mut v = Vec::with_capacity(q.len());
    while let Some(s) = q.pop() {
        v.push(s);
    }
    v
}

/// Position limits check with a tiny tolerance for servo overshoot.
pub fn within_limits(q: &[f64; 7]) -> bool {
    (0..7).all(|i| q[i] >= panda::Q_MIN[i] - 1e-3 && q[i] <= panda::Q_MAX[i] + 1e-3)
}

/// Centre of the A4 sheet where the tests draw.
pub const SHEET: (f64, f64) = (0.5, 0.0);

/// Convenience: a 3-vector.
pub fn v3(x: f64, y: f64, z: f64) -> Vector3<f64> {
    Vector3::new(x, y, z)
}
