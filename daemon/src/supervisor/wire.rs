//! Conversions from the daemon's own types to the schema's wire messages, one place for each:
//! telemetry samples, run results, loop statistics, refusals and the loop's events.

use mimic_shm_schema::{
    CommandResponse, EventKind, EventMsg, Header, LoopStatsMsg, Name, Percentiles, RejectCode,
    RunResultMsg, TelemetryMsg,
};

use crate::protocol::{RtEvent, RunResult};
use crate::rt::clock::now_ns;
use crate::rt::stats::{self, TimingStats};
use crate::rt::telemetry::TelemetrySample;
use crate::supervisor::refusal::Refusal;

/// Copies an RT sample into the wire message (no allocation: it runs on the RT thread).
pub fn telemetry_to_wire(s: &TelemetrySample, dropped: u64, out: &mut TelemetryMsg) {
    out.header = Header::new(s.tick);
    out.tick = s.tick;
    out.sim_time = s.sim_time;
    out.run_id = s.run_id;
    out.phase = s.phase;
    out.state = s.state.code();
    out.plan_revision = s.plan_revision;
    out.q = s.q;
    out.qd = s.qd;
    out.q_cmd = s.q_cmd;
    out.tcp_target = s.tcp_target;
    out.tcp_actual = s.tcp_actual;
    out.ik_residual_pos_m = s.ik_residual_pos;
    out.ik_residual_rot_rad = s.ik_residual_rot;
    out.gripper_width_m = s.gripper_width;
    out.wakeup_lateness_ns = s.wakeup_lateness_ns;
    out.compute_ns = s.compute_ns;
    out.dropped = dropped;
    out.object_pos = s.object_pos;
    out.stamp_ns = now_ns();
    out.run_tick = s.run_tick;
    out.reserved = [0; 24];
}

/// A run's result as sent in its `Finished` event.
pub fn result_to_wire(r: &RunResult) -> RunResultMsg {
    RunResultMsg {
        ticks: r.ticks,
        duration_s: r.duration_s,
        tracking_rms_m: r.tracking_rms_m,
        tracking_max_m: r.tracking_max_m,
        orientation_rms_rad: r.orientation_rms_rad,
        overruns: r.overruns,
        final_tcp: r.final_tcp,
        telemetry_hash: r.telemetry_hash,
        hash_len: 32,
        reserved0: 0,
        start_correction_rad: r.start_correction_rad,
        reserved: [0; 32],
    }
}

/// Percentiles in ns → the wire's µs.
pub fn percentiles_us(p: &stats::Percentiles) -> Percentiles {
    Percentiles {
        p50: p.p50_ns as f64 / 1e3,
        p99: p.p99_ns as f64 / 1e3,
        p999: p.p999_ns as f64 / 1e3,
        max: p.max_ns as f64 / 1e3,
    }
}

/// Loop statistics over one interval (`window_s` long; 0 for the cumulative figures).
pub fn loop_stats(
    t: &TimingStats,
    executed: u64,
    skipped: u64,
    elapsed: u64,
    overruns: u64,
    dropped: u64,
    window_s: f64,
) -> LoopStatsMsg {
    LoopStatsMsg {
        wakeup_latency_us: percentiles_us(&t.wakeup_lateness),
        compute_us: percentiles_us(&t.compute),
        period_us: percentiles_us(&t.period),
        executed,
        skipped,
        elapsed,
        overruns,
        telemetry_dropped: dropped,
        window_s,
    }
}

/// The response `resp`, refused for `refusal`'s reason (and phase, for an infeasible motion).
pub fn reject(resp: CommandResponse, refusal: &Refusal) -> CommandResponse {
    let mut r = resp.reject(refusal.code, &refusal.why);
    r.infeasible_phase = refusal.phase.unwrap_or(-1.0);
    r
}

/// The `Rejected` event of a refused request.
pub fn rejected_event(run_id: u64, skill: Name, refusal: &Refusal) -> EventMsg {
    let mut ev = EventMsg::new(0, EventKind::Rejected, run_id, skill, &refusal.why);
    ev.code = refusal.code as u32;
    ev
}

/// The client-facing event of a loop event about a motion of `skill` (`None` for events only
/// the daemon's log records).
pub fn event_msg(ev: &RtEvent, skill: Name) -> Option<EventMsg> {
    Some(match *ev {
        RtEvent::Started { run_id, tick } => {
            let mut e = EventMsg::new(0, EventKind::Started, run_id, skill, "motion started");
            e.tick = tick;
            e
        }
        RtEvent::Finished(r) => {
            let detail = format!(
                "tracking rms {:.3} mm, max {:.3} mm",
                r.tracking_rms_m * 1e3,
                r.tracking_max_m * 1e3
            );
            let mut e = EventMsg::new(0, EventKind::Finished, r.run_id, r.skill, &detail);
            e.result = result_to_wire(&r);
            e
        }
        RtEvent::Faulted { run_id, reason } => {
            EventMsg::new(0, EventKind::Fault, run_id, skill, &reason.to_string())
        }
        RtEvent::Stopped { run_id, estop } => {
            let what = if estop {
                "emergency stop: arm at rest"
            } else {
                "stopped: arm at rest"
            };
            EventMsg::new(0, EventKind::Stopped, run_id, skill, what)
        }
        RtEvent::Rejected { run_id, reason } => rejected_event(
            run_id,
            skill,
            &Refusal::new(
                RejectCode::Busy,
                format!("the real-time loop refused the command: {reason:?}"),
            ),
        ),
        RtEvent::Changed {
            run_id,
            revision,
            run_tick,
        } => {
            let detail = format!("change {revision} applied at run tick {run_tick}");
            let mut e = EventMsg::new(0, EventKind::Adapted, run_id, skill, &detail);
            e.tick = run_tick;
            e.code = revision;
            e
        }
        RtEvent::Executing { .. } | RtEvent::GripperCommanded { .. } | RtEvent::Overrun { .. } => {
            return None
        }
    })
}
