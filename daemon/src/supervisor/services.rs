//! The daemon's iceoryx2 side: node, stale-resource cleanup, single-instance guard, the two
//! request/response servers, the events publisher and the telemetry sink of the RT thread.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use iceoryx2::node::NodeView;
use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::*;
use mimic_shm_schema::{
    daemon_node_name, qos, service_name, wake_service_name, CommandRequest, CommandResponse,
    EventMsg, Header, Service as Svc, SkillAck, SkillMessage, TelemetryMsg,
};

use crate::rt::telemetry::{TelemetrySample, TelemetrySink};
use crate::supervisor::wire::telemetry_to_wire;

/// The iceoryx2 service flavour: inter-process, shared memory.
pub type Ipc = ipc::Service;
/// Server of the skills service.
pub type SkillsServer = Server<Ipc, SkillMessage, (), SkillAck, ()>;
/// Server of the commands service.
pub type CommandsServer = Server<Ipc, CommandRequest, (), CommandResponse, ()>;
/// Publisher of events.
pub type EventsPublisher = Publisher<Ipc, EventMsg, ()>;
/// Publisher of telemetry.
pub type TelemetryPublisher = Publisher<Ipc, TelemetryMsg, ()>;
/// Listener of the wake-up event service.
pub type WakeListener = Listener<Ipc>;

/// Notifiers of the wake-up service: one per connected client, so as many as command clients.
const WAKE_MAX_NOTIFIERS: usize = qos::COMMANDS_MAX_CLIENTS;

/// Why the services could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// Another live daemon serves this instance.
    #[error("a mimicd (pid {pid}) already serves instance {instance:?}; stop it first or pick another name with --instance")]
    AlreadyRunning {
        /// The instance.
        instance: String,
        /// Its process id (0 when unknown).
        pid: u32,
    },
    /// An iceoryx2 call failed.
    #[error("iceoryx2: {what} failed: {detail}")]
    Ipc {
        /// What was attempted.
        what: String,
        /// The error.
        detail: String,
    },
}

fn ipc_err(what: impl Into<String>) -> impl FnOnce(String) -> ServiceError {
    let what = what.into();
    move |detail| ServiceError::Ipc { what, detail }
}

/// Result of scanning the node registry at start.
#[derive(Debug, Default, Clone, Copy)]
pub struct Scan {
    /// Dead nodes whose stale resources were removed.
    pub cleaned: u64,
    /// Dead nodes that could not be removed (permissions).
    pub failed: u64,
    /// Process id of a live daemon node of this instance.
    pub live_daemon_pid: Option<u32>,
}

/// Removes stale resources of dead nodes (crashed daemons or clients) and looks for a live daemon
/// node named `mimicd/<instance>`.
pub fn scan_nodes(instance: &str) -> Result<Scan, ServiceError> {
    let wanted = daemon_node_name(instance);
    let mut scan = Scan::default();
    Node::<Ipc>::list(Config::global_config(), |state| {
        match state {
            NodeState::Alive(view) => {
                if let Some(d) = view.details() {
                    if d.name().as_str() == wanted
                        && d.process_id().value() as u32 != std::process::id()
                    {
                        scan.live_daemon_pid = Some(d.process_id().value() as u32);
                    }
                }
            }
            NodeState::Dead(view) => {
                match view.blocking_remove_stale_resources(Duration::from_millis(500)) {
                    Ok(()) => scan.cleaned += 1,
                    Err(_) => scan.failed += 1,
                }
            }
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
        }
        CallbackProgression::Continue
    })
    .map_err(|e| ipc_err("listing nodes")(format!("{e:?}")))?;
    Ok(scan)
}

/// The supervisor's ports. Dropping it removes the services (the daemon owns them).
pub struct Services {
    /// The daemon's node, named `mimicd/<instance>`.
    pub node: Node<Ipc>,
    /// Skills server.
    pub skills: SkillsServer,
    /// Commands server.
    pub commands: CommandsServer,
    /// Events publisher.
    pub events: EventsPublisher,
    /// Keeps the telemetry service alive while the RT thread's publisher comes and goes.
    pub telemetry_factory:
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, TelemetryMsg, ()>,
    /// Woken by clients right after they send a request (the supervisor waits on it; `None`
    /// only while the supervisor's loop holds it).
    pub wake: Option<WakeListener>,
    _wake_factory: iceoryx2::service::port_factory::event::PortFactory<Ipc>,
    event_seq: u64,
    /// Events that could not be published.
    pub events_dropped: u64,
}

fn sname(instance: &str, s: Svc) -> Result<ServiceName, ServiceError> {
    let n = service_name(instance, s);
    ServiceName::new(&n).map_err(|e| ipc_err(format!("service name {n:?}"))(format!("{e:?}")))
}

fn wake_sname(instance: &str) -> Result<ServiceName, ServiceError> {
    let n = wake_service_name(instance);
    ServiceName::new(&n).map_err(|e| ipc_err(format!("service name {n:?}"))(format!("{e:?}")))
}

/// Creates a request/response service with the shared settings and its (single) server.
/// `busy` turns "too many servers" into [`ServiceError::AlreadyRunning`].
fn request_response_server<Req, Resp>(
    node: &Node<Ipc>,
    name: &ServiceName,
    max_clients: usize,
    what: &str,
    busy: impl Fn(&str, String) -> ServiceError,
) -> Result<Server<Ipc, Req, (), Resp, ()>, ServiceError>
where
    Req: core::fmt::Debug + ZeroCopySend,
    Resp: core::fmt::Debug + ZeroCopySend,
{
    node.service_builder(name)
        .request_response::<Req, Resp>()
        .max_servers(qos::MAX_SERVERS)
        .max_clients(max_clients)
        .max_active_requests_per_client(qos::MAX_ACTIVE_REQUESTS_PER_CLIENT)
        .max_response_buffer_size(qos::MAX_RESPONSE_BUFFER)
        .max_loaned_requests(1)
        .max_nodes(qos::MAX_NODES)
        .enable_fire_and_forget_requests(false)
        .open_or_create()
        .map_err(|e| ipc_err(format!("{what} service"))(format!("{e:?}")))?
        .server_builder()
        .backpressure_strategy(BackpressureStrategy::DiscardData)
        .create()
        .map_err(|e| busy(&format!("{what} server"), format!("{e:?}")))
}

/// Opens or creates the telemetry service with the shared settings.
pub fn telemetry_service(
    node: &Node<Ipc>,
    instance: &str,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, TelemetryMsg, ()>,
    ServiceError,
> {
    node.service_builder(&sname(instance, Svc::Telemetry)?)
        .publish_subscribe::<TelemetryMsg>()
        .max_publishers(qos::MAX_PUBLISHERS)
        .max_subscribers(qos::TELEMETRY_MAX_SUBSCRIBERS)
        .subscriber_max_buffer_size(qos::TELEMETRY_BUFFER)
        .history_size(0)
        .enable_safe_overflow(true)
        .max_nodes(qos::MAX_NODES)
        .open_or_create()
        .map_err(|e| ipc_err("telemetry service")(format!("{e:?}")))
}

impl Services {
    /// Creates the node and all services of `instance`. Refuses when a live daemon has them.
    pub fn create(instance: &str) -> Result<Services, ServiceError> {
        let node_name = NodeName::new(&daemon_node_name(instance))
            .map_err(|e| ipc_err("node name")(format!("{e:?}")))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<Ipc>()
            .map_err(|e| ipc_err("creating the node")(format!("{e:?}")))?;
        let busy = |what: &str, e: String| {
            if e.contains("ExceedsMaxSupported") || e.contains("ExceedsMaxNumberOf") {
                ServiceError::AlreadyRunning {
                    instance: instance.to_string(),
                    pid: 0,
                }
            } else {
                ServiceError::Ipc {
                    what: what.to_string(),
                    detail: e,
                }
            }
        };
        let skills = request_response_server::<SkillMessage, SkillAck>(
            &node,
            &sname(instance, Svc::Skills)?,
            qos::SKILLS_MAX_CLIENTS,
            "skills",
            busy,
        )?;
        let commands = request_response_server::<CommandRequest, CommandResponse>(
            &node,
            &sname(instance, Svc::Commands)?,
            qos::COMMANDS_MAX_CLIENTS,
            "commands",
            busy,
        )?;
        let events_svc = node
            .service_builder(&sname(instance, Svc::Events)?)
            .publish_subscribe::<EventMsg>()
            .max_publishers(qos::MAX_PUBLISHERS)
            .max_subscribers(qos::EVENTS_MAX_SUBSCRIBERS)
            .subscriber_max_buffer_size(qos::EVENTS_BUFFER)
            .history_size(0)
            .enable_safe_overflow(true)
            .max_nodes(qos::MAX_NODES)
            .open_or_create()
            .map_err(|e| ipc_err("events service")(format!("{e:?}")))?;
        let events = events_svc
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| busy("events publisher", format!("{e:?}")))?;
        let telemetry_factory = telemetry_service(&node, instance)?;
        let wake_factory = node
            .service_builder(&wake_sname(instance)?)
            .event()
            .max_listeners(1)
            .max_notifiers(WAKE_MAX_NOTIFIERS)
            .max_nodes(qos::MAX_NODES)
            .open_or_create()
            .map_err(|e| ipc_err("wake service")(format!("{e:?}")))?;
        let wake = wake_factory
            .listener_builder()
            .create()
            .map_err(|e| busy("wake listener", format!("{e:?}")))?;
        Ok(Services {
            node,
            skills,
            commands,
            events,
            telemetry_factory,
            wake: Some(wake),
            _wake_factory: wake_factory,
            event_seq: 0,
            events_dropped: 0,
        })
    }

    /// Publishes one event (never blocks; a failure is counted).
    pub fn publish_event(&mut self, mut ev: EventMsg) {
        self.event_seq += 1;
        ev.header = Header::new(self.event_seq);
        if self.events.send_copy(ev).is_err() {
            self.events_dropped += 1;
        }
    }
}

/// The RT thread's telemetry sink: one iceoryx2 publisher, created inside the RT thread (ports
/// are not `Send`). `publish` loans a slot, writes it and sends; when no slot is free the sample
/// is dropped and counted, never waited for.
pub struct IpcTelemetrySink {
    // Field order matters: the publisher must drop before the node.
    publisher: Option<TelemetryPublisher>,
    _factory: Option<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, TelemetryMsg, ()>,
    >,
    _node: Option<Node<Ipc>>,
    dropped: u64,
    shared_dropped: Arc<AtomicU64>,
}

impl IpcTelemetrySink {
    /// Creates a node `mimicd/<instance>/rt` and a telemetry publisher. On failure the sink
    /// discards everything (the loop must run anyway) and the error is returned for logging.
    pub fn create(
        instance: &str,
        shared_dropped: Arc<AtomicU64>,
    ) -> (IpcTelemetrySink, Option<String>) {
        let make = || -> Result<IpcTelemetrySink, ServiceError> {
            let name = NodeName::new(&format!("mimicd/{instance}/rt"))
                .map_err(|e| ipc_err("node name")(format!("{e:?}")))?;
            let node = NodeBuilder::new()
                .name(&name)
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<Ipc>()
                .map_err(|e| ipc_err("creating the rt node")(format!("{e:?}")))?;
            let factory = telemetry_service(&node, instance)?;
            let publisher = factory
                .publisher_builder()
                .max_loaned_samples(1)
                .backpressure_strategy(BackpressureStrategy::DiscardData)
                .create()
                .map_err(|e| ipc_err("telemetry publisher")(format!("{e:?}")))?;
            Ok(IpcTelemetrySink {
                publisher: Some(publisher),
                _factory: Some(factory),
                _node: Some(node),
                dropped: 0,
                shared_dropped: shared_dropped.clone(),
            })
        };
        match make() {
            Ok(s) => (s, None),
            Err(e) => (
                IpcTelemetrySink {
                    publisher: None,
                    _factory: None,
                    _node: None,
                    dropped: 0,
                    shared_dropped,
                },
                Some(e.to_string()),
            ),
        }
    }

    /// Samples dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

impl TelemetrySink for IpcTelemetrySink {
    fn publish(&mut self, sample: &TelemetrySample) {
        let Some(publisher) = &self.publisher else {
            return;
        };
        match publisher.loan_uninit() {
            Ok(mut slot) => {
                // SAFETY: TelemetryMsg is plain data; zero is a valid value, then every field is set.
                let msg = unsafe { mimic_shm_schema::zero_in_place(slot.payload_mut()) };
                telemetry_to_wire(sample, self.dropped, msg);
                // SAFETY: the payload was fully initialised above.
                let slot = unsafe { slot.assume_init() };
                if slot.send().is_err() {
                    self.dropped += 1;
                }
            }
            Err(_) => self.dropped += 1,
        }
        self.shared_dropped.store(self.dropped, Ordering::Relaxed);
    }
}
