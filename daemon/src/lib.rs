//! The mimicd control daemon as a library: the real-time loop, its pipeline stages, and the
//! supervisor that serves clients.
//!
//! The folders are the two sides; the files beside them are what both sides share.
//!
//! - [`rt`], the real-time side, one thread at 1 kHz, per tick: [`rt::executor`] (state machine;
//!   target pose from the [`plan`]) → [`ik`] (damped least squares within the [`limits`]) →
//!   [`rt::actuation`] (servo targets) → `mj_step` → [`rt::telemetry`] sample, recorded by the
//!   [`rt::recorder`] while a motion is tracked → [`rt::stats`]. [`rt`] owns the thread and the
//!   [`rt::clock`]; [`rt::objects`] binds the scene's loose bodies.
//! - [`supervisor`], the non-real-time side: serves the iceoryx2 [`supervisor::services`]; pushed
//!   skills go to the [`supervisor::store`]; [`supervisor::planning`] turns a request into a plan
//!   ([`supervisor::condition`] on via points and goals, then the [`feasibility`] dry run of the
//!   same IK over the whole motion), on the planner thread ([`supervisor::worker`]);
//!   [`supervisor::status`] answers status queries; [`supervisor::wire`] builds the schema's
//!   messages; a [`supervisor::refusal`] says why a request is refused; [`supervisor::log`]
//!   escapes and rate-limits what clients cause in the log; [`supervisor::signals`] is the
//!   termination request (SIGINT/SIGTERM only).
//! - E-stops bypass the supervisor: the RT loop reads the e-stop line
//!   ([`mimic_shm_schema::estop`]) every tick.
//! - Shared: [`protocol`] is what the thread and the supervisor exchange; a [`plan`] is what the
//!   thread executes, and only [`feasibility`] makes one executable; [`ik`], [`limits`] and
//!   [`motion`] (Ruckig) serve the loop and the dry run alike; [`global_ik`] solves the poses
//!   nobody tracks yet (a start the loop's IK misses from its seed, a move's goal, an IK query),
//!   off the real-time thread; the 7-value pose layout is [`mimic_sim::pose`]; [`config`] the daemon's
//!   configuration file.
//!
//! The robot is bound once per model: [`mimic_sim::panda::Arm`] (addresses and joint ranges),
//! shared by the IK, the limits, the executor and the feasibility check. Joint-space vectors are
//! [`mimic_sim::panda::Vector7`].

pub mod config;
pub mod feasibility;
pub mod global_ik;
pub mod ik;
pub mod limits;
pub mod motion;
pub mod plan;
pub mod protocol;
pub mod rt;
pub mod supervisor;

pub use rt::RtError;
