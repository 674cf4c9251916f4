//! The loop's events as clients and the log see them: published on the events service with the
//! skill of their run, and written to the daemon's log.

use crate::protocol::RtEvent;
use crate::supervisor::{wire, Supervisor};

impl Supervisor {
    /// Publishes the loop's events to clients and keeps the books of the runs they end.
    pub(super) fn forward_events(&mut self) {
        while let Some(ev) = self.rt.poll_event() {
            log_event(&ev);
            let (run_id, ends_run) = match ev {
                RtEvent::Started { run_id, .. } => (run_id, false),
                RtEvent::Finished(r) => (r.run_id, true),
                RtEvent::Rejected { run_id, reason } if reason.is_change() => {
                    // A refused change leaves its run running.
                    self.change_refused(run_id);
                    (run_id, false)
                }
                RtEvent::Rejected { run_id, .. } => (run_id, true),
                RtEvent::Changed { run_id, .. } => (run_id, false),
                RtEvent::Faulted { run_id, .. } | RtEvent::Stopped { run_id, .. } => {
                    // A fault or a stop ends whatever motion was running.
                    self.active_run = None;
                    (run_id, true)
                }
                RtEvent::Executing { .. }
                | RtEvent::GripperCommanded { .. }
                | RtEvent::Overrun { .. } => continue,
            };
            let msg = wire::event_msg(&ev, self.skill_of(run_id));
            if ends_run {
                self.end_run(run_id);
            }
            if let Some(msg) = msg {
                self.svc.publish_event(msg);
            }
        }
    }
}

/// The daemon's log line of a loop event.
fn log_event(ev: &RtEvent) {
    match *ev {
        RtEvent::Started { .. } => {}
        RtEvent::Executing {
            run_id,
            start_correction_rad,
        } => tracing::debug!(run_id, start_correction_rad, "executing"),
        RtEvent::Finished(r) => tracing::info!(
            run_id = r.run_id,
            rms_mm = r.tracking_rms_m * 1e3,
            max_mm = r.tracking_max_m * 1e3,
            hash = %r.hash_hex(),
            "run finished"
        ),
        RtEvent::Faulted { run_id, reason } => tracing::warn!(run_id, "fault: {reason}"),
        RtEvent::Stopped { run_id, estop } => tracing::info!(run_id, estop, "stopped"),
        RtEvent::Rejected { run_id, reason } => {
            tracing::warn!(run_id, "the real-time loop refused the command: {reason:?}")
        }
        RtEvent::GripperCommanded { width_m } => tracing::info!(width_m, "gripper commanded"),
        RtEvent::Changed {
            run_id,
            revision,
            run_tick,
        } => tracing::info!(run_id, revision, run_tick, "change applied"),
        RtEvent::Overrun {
            tick,
            overruns,
            skipped,
            max_late_ns,
        } => tracing::warn!(
            tick,
            overruns,
            skipped,
            max_late_us = max_late_ns / 1000,
            "control loop fell behind"
        ),
    }
}
