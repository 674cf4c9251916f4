//! The mimicd control daemon as a library: the real-time loop, its pipeline stages, and the
//! supervisor that serves clients.
//!
//! Real-time side, per tick: [`executor`] (state machine; target pose from the [`plan`]) →
//! [`ik`] (damped least squares within the [`limits`]) → [`actuation`] (servo targets) →
//! `mj_step` → [`telemetry`] sample, recorded by the [`recorder`] while a motion is tracked →
//! [`stats`]. [`rt`] owns the thread and the [`clock`]; [`motion`] wraps Ruckig; [`objects`]
//! binds the scene's loose bodies; [`protocol`] is what the thread and the supervisor exchange.
//!
//! Supervisor side: [`supervisor`] serves the iceoryx2 [`services`]; pushed skills go to the
//! [`store`]; [`planning`] turns a request into a plan ([`condition`] on via points and goals,
//! then the [`feasibility`] dry run of the same IK over the whole motion); [`status`] answers
//! status queries; [`wire`] builds the schema's messages; a [`refusal`] says why a request is
//! refused. [`pose`] is the 7-value pose layout both sides use.
//!
//! The robot is bound once per model: [`mimic_sim::panda::Arm`] (addresses and joint ranges),
//! shared by the IK, the limits, the executor and the feasibility check. Joint-space vectors are
//! [`mimic_sim::panda::Vector7`].

pub mod actuation;
pub mod clock;
pub mod condition;
pub mod config;
pub mod executor;
pub mod feasibility;
pub mod ik;
pub mod limits;
pub mod motion;
pub mod objects;
pub mod plan;
pub mod planning;
pub mod pose;
pub mod protocol;
pub mod recorder;
pub mod refusal;
pub mod rt;
pub mod services;
pub mod stats;
pub mod status;
pub mod store;
pub mod supervisor;
pub mod telemetry;
pub mod wire;

pub use rt::RtError;
