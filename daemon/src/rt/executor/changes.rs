//! Changes of the running ProMP run (retargets, speed changes) waiting for the run tick they
//! apply at, and how a due one is applied: in order of their revisions, each at its tick or,
//! when the run is already past it, refused with every change after it (they build on it).

use crate::feasibility::{CheckedChange, CheckedPlan};
use crate::plan::Reference;
use crate::protocol::{Outbox, RejectReason, Retired, RtEvent};
use crate::rt::recorder::Recorder;

/// Changes the loop holds at most: more wait on the supervisor's side.
pub const MAX_PENDING_CHANGES: usize = 4;

/// The changes accepted and not applied yet, in order of their revisions. Fixed size.
#[derive(Debug, Default)]
pub(super) struct PendingChanges {
    slots: [Option<Box<CheckedChange>>; MAX_PENDING_CHANGES],
    len: usize,
}

/// Ticks of a retarget's blend and of a speed change's ramp.
#[derive(Clone, Copy, Debug)]
pub(super) struct ChangeWindows {
    pub(super) blend_ticks: u64,
    pub(super) ramp_ticks: u64,
}

impl PendingChanges {
    /// Changes waiting.
    pub(super) fn len(&self) -> usize {
        self.len
    }

    /// Takes `change` as the next one if its revision is `expected` and there is room; else
    /// gives it back with the reason.
    pub(super) fn accept(
        &mut self,
        change: Box<CheckedChange>,
        expected: u32,
    ) -> Result<(), (Box<CheckedChange>, RejectReason)> {
        if change.revision() != expected || self.len == MAX_PENDING_CHANGES {
            return Err((change, RejectReason::ChangeOutOfOrder));
        }
        self.slots[self.len] = Some(change);
        self.len += 1;
        Ok(())
    }

    fn pop_front(&mut self) -> Option<Box<CheckedChange>> {
        if self.len == 0 {
            return None;
        }
        let first = self.slots[0].take();
        for i in 1..self.len {
            self.slots[i - 1] = self.slots[i].take();
        }
        self.len -= 1;
        first
    }

    /// Refuses every waiting change with `reason` (as events, when `tell`) and hands the boxes
    /// back.
    pub(super) fn refuse_all(&mut self, reason: RejectReason, tell: bool, out: &mut Outbox<'_>) {
        while let Some(c) = self.pop_front() {
            if tell {
                out.emit(RtEvent::Rejected {
                    run_id: c.run_id(),
                    reason,
                });
            }
            out.retire(Retired::Change(c));
        }
    }

    /// Before run tick `run_tick` of `reference`: applies the changes due on it; a change whose
    /// tick has passed is refused, with all after it.
    pub(super) fn apply_due(
        &mut self,
        run_tick: u64,
        reference: &mut Reference<Box<CheckedPlan>>,
        windows: ChangeWindows,
        recorder: &mut Recorder,
        out: &mut Outbox<'_>,
    ) {
        while let Some(at) = self.slots[0].as_ref().map(|c| c.at_tick()) {
            if at > run_tick {
                return;
            }
            if at < run_tick {
                return self.refuse_all(RejectReason::ChangeLate, true, out);
            }
            let Some(mut change) = self.pop_front() else {
                return;
            };
            if let Some(plan) = change.take_plan() {
                if let Some(earlier) = reference.switch(plan, run_tick, windows.blend_ticks) {
                    out.retire(Retired::Plan(earlier));
                }
            } else if let Some(rate) = change.rate() {
                reference.change_rate(rate, run_tick, windows.ramp_ticks);
            }
            recorder.note_change(run_tick, change.digest());
            out.emit(RtEvent::Changed {
                run_id: change.run_id(),
                revision: reference.revision(),
                run_tick,
            });
            out.retire(Retired::Change(change));
        }
    }
}
