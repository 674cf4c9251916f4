//! The planner's thread: the long work of a request, off the supervisor's thread.
//!
//! Conditioning a skill, the feasibility dry run of a run, the reachability check of a move and
//! IK queries take from under a millisecond to a few hundred (an IK query may ask for 10 000
//! iterations). The supervisor hands them to this thread through a bounded queue of
//! [`QUEUE_CAPACITY`] jobs and keeps serving; a full queue is a refusal ("busy"), never a
//! wait. A finished job comes back on another queue and the supervisor is woken to answer it.
//!
//! ```text
//! supervisor ──Job──► [bounded queue] ──► planner thread: condition → plan_run / plan_move / solve_ik
//! supervisor ◄──Done── [queue] ◄───────── (then a wake-up notification)
//! ```

use std::path::Path;
use std::sync::Arc;
use std::thread::JoinHandle;

use crossbeam::channel::{self, Receiver, Sender, TrySendError};
use mimic_shm_schema::{IkParams, IkResultMsg, MoveParams, RunParams, TelemetryMsg};

use crate::feasibility::{Course, FeasibilityOptions};
use crate::plan::LinearPlan;
use crate::supervisor::condition;
use crate::supervisor::planning::{self, ChangeRequest, PlannedChange, PlannedRun, Planner};
use crate::supervisor::refusal::Refusal;
use crate::supervisor::services::{Instance, WakeNotifier};
use crate::supervisor::store::StoredSkill;

/// Jobs waiting for the planner (the one it works on is not counted).
pub const QUEUE_CAPACITY: usize = 4;

/// What to work out.
#[derive(Debug)]
pub enum Work {
    /// Condition `skill` for run `run_id` and check the whole motion.
    Run {
        /// The run's id.
        run_id: u64,
        /// The skill, as stored when the request arrived.
        skill: Arc<StoredSkill>,
        /// The request's parameters (validated).
        params: Box<RunParams>,
        /// The latest telemetry sample when the request arrived (where the approach starts).
        last: Option<TelemetryMsg>,
    },
    /// Plan move `run_id` from the arm as `last` shows it.
    Move {
        /// The move's id.
        run_id: u64,
        /// The request's parameters (validated).
        params: MoveParams,
        /// The latest telemetry sample when the request arrived.
        last: Option<TelemetryMsg>,
    },
    /// Plan a change of the run following `course` at run tick `at_tick`.
    Change {
        /// The run's course so far.
        course: Box<Course>,
        /// The run's skill.
        skill: Arc<StoredSkill>,
        /// The run's via points and goal so far (and its offset).
        book: Box<RunParams>,
        /// What is asked for.
        request: Box<ChangeRequest>,
        /// The run tick it is to apply at.
        at_tick: u64,
    },
    /// Answer an IK query, seeded by the request or by `last`.
    Ik {
        /// The request's parameters (validated).
        params: IkParams,
        /// The latest telemetry sample when the request arrived.
        last: Option<TelemetryMsg>,
    },
}

/// A job: the work and the ticket its answer comes back with.
#[derive(Debug)]
pub struct Job {
    /// Chosen by the supervisor, returned in [`Done::ticket`].
    pub ticket: u64,
    /// The work.
    pub work: Work,
}

/// The outcome of a job.
#[derive(Debug)]
pub enum Outcome {
    /// A checked run, or why not.
    Run(Result<PlannedRun, Refusal>),
    /// A checked move, or why not.
    Move(Result<Box<LinearPlan>, Refusal>),
    /// A checked change of a running skill, or why not.
    Change(Result<PlannedChange, Refusal>),
    /// An IK answer, and why it is refused when it did not converge.
    Ik(IkResultMsg, Option<Refusal>),
}

/// A finished job.
#[derive(Debug)]
pub struct Done {
    /// The job's ticket.
    pub ticket: u64,
    /// What came out.
    pub outcome: Outcome,
}

/// The planner's queue had no room for a job (it was dropped).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct QueueFull;

/// The supervisor's side of the planner thread.
pub struct Worker {
    jobs: Option<Sender<Job>>,
    done: Receiver<Done>,
    join: Option<JoinHandle<()>>,
    /// What the model's gripper can open to, m (known once the planner has loaded the model).
    gripper_range: (f64, f64),
    /// The model's timestep, s.
    dt: f64,
}

impl Worker {
    /// Starts the planner thread on its own copy of `scene`. With `wake`, it notifies the
    /// instance's wake-up service after each job (from its own node, `mimicd/<instance>/planner`).
    /// Returns once the model is loaded, or why it could not be.
    pub fn spawn(
        scene: &Path,
        opts: FeasibilityOptions,
        wake: Option<Instance>,
    ) -> anyhow::Result<Worker> {
        let (jobs_tx, jobs_rx) = channel::bounded::<Job>(QUEUE_CAPACITY);
        // Never full: at most QUEUE_CAPACITY + 1 jobs are out at once.
        let (done_tx, done_rx) = channel::bounded::<Done>(QUEUE_CAPACITY + 2);
        let (ready_tx, ready_rx) = channel::bounded::<anyhow::Result<((f64, f64), f64)>>(1);
        let scene = scene.to_path_buf();
        let join = std::thread::Builder::new()
            .name("mimicd-planner".into())
            .spawn(move || {
                let planner = Planner::new(&scene, opts);
                let notifier =
                    wake.map(|i| WakeNotifier::create(&i, &format!("mimicd/{}/planner", i.name)));
                let (mut planner, notifier) = match (planner, notifier.transpose()) {
                    (Ok(p), Ok(n)) => (p, n),
                    (Err(e), _) => {
                        let _ = ready_tx.send(Err(e));
                        return;
                    }
                    (_, Err(e)) => {
                        let _ = ready_tx.send(Err(e.into()));
                        return;
                    }
                };
                let _ = ready_tx.send(Ok((planner.gripper_width_range(), planner.dt())));
                for job in jobs_rx.iter() {
                    let outcome = work_out(&mut planner, job.work);
                    if done_tx
                        .send(Done {
                            ticket: job.ticket,
                            outcome,
                        })
                        .is_err()
                    {
                        return;
                    }
                    if let Some(n) = &notifier {
                        n.notify();
                    }
                }
            })?;
        match ready_rx.recv() {
            Ok(Ok((gripper_range, dt))) => Ok(Worker {
                jobs: Some(jobs_tx),
                done: done_rx,
                join: Some(join),
                gripper_range,
                dt,
            }),
            Ok(Err(e)) => {
                let _ = join.join();
                Err(e)
            }
            Err(_) => {
                let _ = join.join();
                anyhow::bail!("the planner thread ended while starting")
            }
        }
    }

    /// Refuses a gripper width outside the model's range (at once: no planning needed).
    pub fn check_gripper(&self, width_m: f64) -> Result<(), Refusal> {
        planning::check_gripper(self.gripper_range, width_m)
    }

    /// The model's timestep (one tick of the loop), s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Queues a job; refuses it at once when [`QUEUE_CAPACITY`] jobs are waiting.
    pub fn submit(&self, job: Job) -> Result<(), QueueFull> {
        match &self.jobs {
            Some(tx) => tx.try_send(job).map_err(|e| match e {
                TrySendError::Full(_) | TrySendError::Disconnected(_) => QueueFull,
            }),
            None => Err(QueueFull),
        }
    }

    /// A finished job, if any (never blocks).
    pub fn try_done(&self) -> Option<Done> {
        self.done.try_recv().ok()
    }

    /// Jobs waiting (not counting the one being worked on).
    pub fn waiting(&self) -> usize {
        self.jobs.as_ref().map_or(0, Sender::len)
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        // Closing the queue ends the thread after its current job.
        self.jobs = None;
        if let Some(j) = self.join.take() {
            let _ = j.join();
        }
    }
}

fn work_out(planner: &mut Planner, work: Work) -> Outcome {
    match work {
        Work::Run {
            run_id,
            skill,
            params,
            last,
        } => Outcome::Run(condition::prepare(&skill, &params).and_then(|prepared| {
            planner.plan_run(
                run_id,
                &skill.name,
                &skill,
                &prepared,
                &params,
                last.as_ref(),
            )
        })),
        Work::Move {
            run_id,
            params,
            last,
        } => Outcome::Move(planner.plan_move(run_id, &params, last.as_ref())),
        Work::Change {
            course,
            skill,
            book,
            request,
            at_tick,
        } => Outcome::Change(planner.plan_change(&course, &skill, &book, &request, at_tick)),
        Work::Ik { params, last } => {
            let (result, refusal) = planner.solve_ik(&params, last.as_ref());
            Outcome::Ik(result, refusal)
        }
    }
}
