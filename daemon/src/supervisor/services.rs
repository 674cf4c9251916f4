//! The daemon's iceoryx2 side: node, stale-resource cleanup, single-instance guard, the two
//! request/response servers, the events publisher and the telemetry sink of the RT thread.
//!
//! Every node is built in the instance's [`Domain`] and every service sized by its
//! [`Limits`] ([`Instance`] carries both).

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use iceoryx2::node::NodeView;
use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::*;
use mimic_shm_schema::domain::{Access, Domain};
use mimic_shm_schema::qos::{self, Limits};
use mimic_shm_schema::{
    daemon_node_name, service_name, wake_service_name, CommandRequest, CommandResponse, EventMsg,
    Header, Service as Svc, SkillAck, SkillMessage, TelemetryMsg,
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

/// What every node of the daemon needs to reach the instance's services: the instance name,
/// its domain and the service limits.
#[derive(Debug, Clone)]
pub struct Instance {
    /// The instance name.
    pub name: String,
    /// Where its services live.
    pub domain: Domain,
    /// How many processes may use each service.
    pub limits: Limits,
}

impl Instance {
    /// A node named `name` in the instance's domain. Signals are not iceoryx2's business here:
    /// the daemon handles SIGINT/SIGTERM itself ([`crate::supervisor::signals`]).
    pub fn node(&self, name: &str) -> Result<Node<Ipc>, ServiceError> {
        self.node_with(name, self.domain.config())
    }

    /// The real-time thread's node. In a group's domain it never waits for a file to become
    /// readable: iceoryx2 waits up to its creation timeout (1 s) for another process's file it
    /// cannot open yet, and a group member's files become readable only once that member has
    /// shared them, which must not hold up the control loop.
    pub fn rt_node(&self, name: &str) -> Result<Node<Ipc>, ServiceError> {
        let mut config = self.domain.config();
        if matches!(self.domain.access(), Access::Group(_)) {
            config.global.creation_timeout = Duration::ZERO;
        }
        self.node_with(name, config)
    }

    fn node_with(&self, name: &str, config: Config) -> Result<Node<Ipc>, ServiceError> {
        let node_name = NodeName::new(name).map_err(|e| ipc_err("node name")(format!("{e:?}")))?;
        NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| ipc_err(format!("creating the node {name}"))(format!("{e:?}")))
    }
}

/// How often the daemon opens its new files to the group of a group's domain.
pub const SHARE_PERIOD: Duration = Duration::from_millis(20);

/// The thread that keeps the daemon's files in a group's domain open to the group
/// ([`Domain::share_own_files`]): iceoryx2 creates them owner-only, including the ones it
/// creates later (a connection to a new client). Stops when dropped.
pub struct Sharing {
    stop: Arc<std::sync::atomic::AtomicBool>,
    join: Option<std::thread::JoinHandle<()>>,
}

impl Sharing {
    /// Shares the daemon's files once now, then every [`SHARE_PERIOD`] on a thread; `None` for
    /// a user's domain (nothing to share).
    pub fn start(domain: &Domain) -> std::io::Result<Option<Sharing>> {
        if domain.access() == Access::Owner {
            return Ok(None);
        }
        domain.share_own_files();
        let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let (flag, domain) = (stop.clone(), domain.clone());
        let join = std::thread::Builder::new()
            .name("mimicd-share".into())
            .spawn(move || {
                while !flag.load(Ordering::Relaxed) {
                    domain.share_own_files();
                    std::thread::sleep(SHARE_PERIOD);
                }
            })?;
        Ok(Some(Sharing {
            stop,
            join: Some(join),
        }))
    }
}

impl Drop for Sharing {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(j) = self.join.take() {
            let _ = j.join();
        }
    }
}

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

/// Result of scanning the node registry.
#[derive(Debug, Default, Clone, Copy)]
pub struct Scan {
    /// Dead nodes whose stale resources were removed.
    pub cleaned: u64,
    /// Dead nodes that could not be removed (permissions, or another process cleaning them).
    pub failed: u64,
    /// Process id of a live daemon node of this instance.
    pub live_daemon_pid: Option<u32>,
}

/// Removes stale resources of dead nodes (crashed daemons or clients) of `domain` and looks for
/// a live daemon node named `mimicd/<instance>`. `wait`: how long to wait for a node another
/// process is cleaning up.
pub fn scan_nodes(domain: &Domain, instance: &str, wait: Duration) -> Result<Scan, ServiceError> {
    let wanted = daemon_node_name(instance);
    let config = domain.config();
    let mut scan = Scan {
        cleaned: remove_stillborn_nodes(&config),
        ..Scan::default()
    };
    Node::<Ipc>::list(&config, |state| {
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
                let id = view.id().value();
                if view.details().is_none() {
                    // iceoryx2 would clean this node in its default root, not ours (it takes
                    // a node's root from its details). A node loses its details only as the
                    // last step of an interrupted cleanup, so all that is left are its files.
                    if remove_node_files(&config, id) {
                        scan.cleaned += 1;
                    } else {
                        scan.failed += 1;
                    }
                    return CallbackProgression::Continue;
                }
                remove_unfinished_files(&config, id);
                match view.blocking_remove_stale_resources(wait) {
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

/// Age after which a node folder whose creator cannot be identified and that never got its
/// monitor counts as abandoned (creating a node takes microseconds).
const STILLBORN_AGE: Duration = Duration::from_secs(10);
/// Mode of an iceoryx2 node monitor file while it is being created.
const UNFINISHED_MONITOR_MODE: u32 = 0o200;

/// Removes the nodes a process killed while creating its node left behind, and returns how
/// many.
///
/// iceoryx2 0.10 creates a node's folder and details first, then its monitor (three files,
/// write-only until complete); it lists nodes by their complete monitors only. A process killed
/// before its monitor was complete leaves a folder (and monitor files) that no cleanup ever
/// sees. Such a node registered with no service (services are opened after the node exists),
/// so once its creator is known dead (the details name its process; without them, the folder's
/// age tells), removing its files is all there is to do.
fn remove_stillborn_nodes(config: &Config) -> u64 {
    let node_dir = config.global.node_dir();
    let Ok(node_dir) = std::str::from_utf8(node_dir.as_bytes()) else {
        return 0;
    };
    let node_dir = PathBuf::from(node_dir);
    let Ok(entries) = std::fs::read_dir(&node_dir) else {
        return 0;
    };
    // SAFETY: getuid cannot fail.
    let me = unsafe { libc::getuid() };
    let mut removed = 0;
    for entry in entries.flatten() {
        let id = entry.file_name().to_string_lossy().into_owned();
        let Ok(meta) = entry.metadata() else { continue };
        if !meta.is_dir() || meta.uid() != me || !id.bytes().all(|b| b.is_ascii_digit()) {
            continue;
        }
        let Some((_, [monitor, _, _])) = node_paths(config, id.parse().unwrap_or_default()) else {
            continue;
        };
        let complete = std::fs::metadata(&monitor)
            .is_ok_and(|m| m.permissions().mode() & 0o777 != UNFINISHED_MONITOR_MODE);
        if complete {
            continue;
        }
        let dir = entry.path();
        let creator_dead = match creator_pid(&dir) {
            Some(pid) => {
                // SAFETY: kill with signal 0 only checks whether the process exists.
                let rc = unsafe { libc::kill(pid, 0) };
                rc != 0 && errno_is(libc::ESRCH)
            }
            None => meta
                .modified()
                .is_ok_and(|t| t.elapsed().is_ok_and(|age| age > STILLBORN_AGE)),
        };
        if creator_dead && remove_node_files(config, id.parse().unwrap_or_default()) {
            removed += 1;
        }
    }
    removed
}

/// The node folder and the three monitor files of node `id`.
fn node_paths(config: &Config, id: u128) -> Option<(PathBuf, [PathBuf; 3])> {
    let node_dir = config.global.node_dir();
    let node_dir = PathBuf::from(std::str::from_utf8(node_dir.as_bytes()).ok()?);
    let prefix = String::from_utf8_lossy(config.global.prefix.as_bytes()).into_owned();
    let monitor_suffix =
        String::from_utf8_lossy(config.global.node.monitor_suffix.as_bytes()).into_owned();
    let monitor = format!("{prefix}{id}{monitor_suffix}");
    Some((
        node_dir.join(id.to_string()),
        [
            node_dir.join(&monitor),
            node_dir.join(format!("{monitor}_context")),
            node_dir.join(format!("{monitor}_owner_lock")),
        ],
    ))
}

/// Removes what is left of dead node `id` (its monitor files, its folder and the files in it,
/// all of them ours); returns whether the folder is gone.
fn remove_node_files(config: &Config, id: u128) -> bool {
    let Some((dir, monitor_files)) = node_paths(config, id) else {
        return false;
    };
    // SAFETY: getuid cannot fail.
    let me = unsafe { libc::getuid() };
    if let Ok(files) = std::fs::read_dir(&dir) {
        for f in files.flatten() {
            if f.metadata().is_ok_and(|m| m.is_file() && m.uid() == me) {
                let _ = std::fs::remove_file(f.path());
            }
        }
    }
    let gone = match std::fs::remove_dir(&dir) {
        Ok(()) => true,
        Err(e) => e.kind() == std::io::ErrorKind::NotFound,
    };
    if gone {
        for f in &monitor_files {
            let _ = std::fs::remove_file(f);
        }
    }
    gone
}

/// The process a node folder's details name (`process = N`), if they can be read.
fn creator_pid(dir: &std::path::Path) -> Option<i32> {
    let files = std::fs::read_dir(dir).ok()?;
    for f in files.flatten() {
        if f.file_name().to_string_lossy().ends_with(".details") {
            let text = std::fs::read_to_string(f.path()).ok()?;
            return text.lines().find_map(|l| {
                let (k, v) = l.split_once('=')?;
                (k.trim() == "process").then(|| v.trim().parse().ok())?
            });
        }
    }
    None
}

fn errno_is(code: i32) -> bool {
    std::io::Error::last_os_error().raw_os_error() == Some(code)
}

/// Mode of an iceoryx2 static-storage file (node details, service and port tags) while it is
/// being written; it becomes owner read-only once complete.
const UNFINISHED_STORAGE_MODE: u32 = 0o600;
/// The kinds of static storage a node's folder holds.
const NODE_STORAGE_SUFFIXES: [&str; 3] = [".details", ".service_tag", ".port_tag"];

/// Where POSIX shared-memory objects live (iceoryx2 names them `<prefix>...` there).
const SHM_DIR: &str = "/dev/shm";
/// Mode of an iceoryx2 shared-memory object while it is being created (write-only).
const UNFINISHED_SHM_MODE: u32 = 0o200;

/// Removes what a process killed while creating it left half-made, before iceoryx2 cleans up
/// dead node `node_id`: files in its node folder and empty shared-memory objects of its ports.
///
/// iceoryx2 0.10 leaves two kinds of such remains that defeat its own cleanup:
/// - a node's details and its service and port tags are files created owner read-write and
///   made read-only once written. One left in between is never listed by the cleanup (static
///   storage listing skips files still in their creation mode), so the node's folder is never
///   empty, its removal fails, and the dead node is reported as failed on every later cleanup.
///   Such a file holds nothing: a tag is created before the node registers with the service or
///   port it names.
/// - a shared-memory object (a connection) is created empty and write-only, then sized. One
///   left empty makes iceoryx2's cleanup, which opens every connection of the dead node's
///   ports, wait for it forever (its open retries a zero-sized object without a timeout).
///   Nothing can use an empty connection; it names a port of the dead node.
///
/// For a node known dead, removing both is safe; then iceoryx2's cleanup completes.
fn remove_unfinished_files(config: &Config, node_id: u128) {
    let node_dir = config.global.node_dir();
    let Ok(node_dir) = std::str::from_utf8(node_dir.as_bytes()) else {
        return;
    };
    let dir = PathBuf::from(node_dir).join(node_id.to_string());
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return;
    };
    let prefix = String::from_utf8_lossy(config.global.prefix.as_bytes()).into_owned();
    let port_tag_suffix =
        String::from_utf8_lossy(config.global.node.port_tag_suffix.as_bytes()).into_owned();
    // SAFETY: getuid cannot fail.
    let me = unsafe { libc::getuid() };
    let mut ports = Vec::new();
    for entry in entries.flatten() {
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if let Some(port) = name
            .strip_prefix(&prefix)
            .and_then(|n| n.strip_suffix(&port_tag_suffix))
        {
            ports.push(port.to_string());
        }
        let ours =
            name.starts_with(&prefix) && NODE_STORAGE_SUFFIXES.iter().any(|s| name.ends_with(s));
        let unfinished = entry.metadata().is_ok_and(|m| {
            m.is_file()
                && m.uid() == me
                && m.permissions().mode() & 0o777 == UNFINISHED_STORAGE_MODE
        });
        if ours && unfinished {
            let _ = std::fs::remove_file(entry.path());
        }
    }
    if ports.is_empty() {
        return;
    }
    let Ok(objects) = std::fs::read_dir(SHM_DIR) else {
        return;
    };
    for object in objects.flatten() {
        let name = object.file_name();
        let name = name.to_string_lossy();
        let of_a_port = name.starts_with(&prefix)
            && ports
                .iter()
                .any(|p| name.contains(&format!("_{p}_")) || name.contains(&format!("_{p}.")));
        let empty_unfinished = object.metadata().is_ok_and(|m| {
            m.is_file()
                && m.uid() == me
                && m.len() == 0
                && m.permissions().mode() & 0o777 == UNFINISHED_SHM_MODE
        });
        if of_a_port && empty_unfinished {
            let _ = std::fs::remove_file(object.path());
        }
    }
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
        .max_nodes(Limits::nodes_for(max_clients))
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
    instance: &Instance,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, TelemetryMsg, ()>,
    ServiceError,
> {
    let subscribers = instance.limits.telemetry_subscribers;
    node.service_builder(&sname(&instance.name, Svc::Telemetry)?)
        .publish_subscribe::<TelemetryMsg>()
        .max_publishers(qos::MAX_PUBLISHERS)
        .max_subscribers(subscribers)
        .subscriber_max_buffer_size(qos::TELEMETRY_BUFFER)
        .history_size(0)
        .enable_safe_overflow(true)
        .max_nodes(Limits::nodes_for(subscribers))
        .open_or_create()
        .map_err(|e| ipc_err("telemetry service")(format!("{e:?}")))
}

/// Opens or creates the wake-up event service with the shared settings.
fn wake_service(
    node: &Node<Ipc>,
    instance: &Instance,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<Ipc>, ServiceError> {
    let notifiers = instance.limits.wake_notifiers();
    node.service_builder(&wake_sname(&instance.name)?)
        .event()
        .max_listeners(1)
        .max_notifiers(notifiers)
        .max_nodes(Limits::nodes_for(notifiers))
        .open_or_create()
        .map_err(|e| ipc_err("wake service")(format!("{e:?}")))
}

/// A notifier of the supervisor's wake-up service, for a thread of the daemon with its own
/// node (the planner, which wakes the supervisor when a job is done).
pub struct WakeNotifier {
    // Field order matters: the notifier must drop before its service and node.
    notifier: Notifier<Ipc>,
    _factory: iceoryx2::service::port_factory::event::PortFactory<Ipc>,
    _node: Node<Ipc>,
}

impl WakeNotifier {
    /// A node `node_name` and a notifier of `instance`'s wake-up service.
    pub fn create(instance: &Instance, node_name: &str) -> Result<WakeNotifier, ServiceError> {
        let node = instance.node(node_name)?;
        let factory = wake_service(&node, instance)?;
        let notifier = factory
            .notifier_builder()
            .create()
            .map_err(|e| ipc_err("wake notifier")(format!("{e:?}")))?;
        Ok(WakeNotifier {
            notifier,
            _factory: factory,
            _node: node,
        })
    }

    /// Wakes the supervisor (a lost notification only delays it to its next pass).
    pub fn notify(&self) {
        let _ = self.notifier.notify();
    }
}

impl Services {
    /// Creates the node and all services of `instance`. Refuses when a live daemon has them.
    pub fn create(instance: &Instance) -> Result<Services, ServiceError> {
        let node = instance.node(&daemon_node_name(&instance.name))?;
        let limits = instance.limits;
        let name = instance.name.as_str();
        let busy = |what: &str, e: String| {
            if e.contains("ExceedsMaxSupported") || e.contains("ExceedsMaxNumberOf") {
                ServiceError::AlreadyRunning {
                    instance: name.to_string(),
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
            &sname(name, Svc::Skills)?,
            limits.skill_clients,
            "skills",
            busy,
        )?;
        let commands = request_response_server::<CommandRequest, CommandResponse>(
            &node,
            &sname(name, Svc::Commands)?,
            limits.command_clients,
            "commands",
            busy,
        )?;
        let events_svc = node
            .service_builder(&sname(name, Svc::Events)?)
            .publish_subscribe::<EventMsg>()
            .max_publishers(qos::MAX_PUBLISHERS)
            .max_subscribers(limits.event_subscribers)
            .subscriber_max_buffer_size(qos::EVENTS_BUFFER)
            .history_size(0)
            .enable_safe_overflow(true)
            .max_nodes(Limits::nodes_for(limits.event_subscribers))
            .open_or_create()
            .map_err(|e| ipc_err("events service")(format!("{e:?}")))?;
        let events = events_svc
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| busy("events publisher", format!("{e:?}")))?;
        let telemetry_factory = telemetry_service(&node, instance)?;
        let wake_factory = wake_service(&node, instance)?;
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
        instance: &Instance,
        shared_dropped: Arc<AtomicU64>,
    ) -> (IpcTelemetrySink, Option<String>) {
        let make = || -> Result<IpcTelemetrySink, ServiceError> {
            let node = instance.rt_node(&format!("mimicd/{}/rt", instance.name))?;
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
