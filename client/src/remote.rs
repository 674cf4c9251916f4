//! A daemon on another host, over Zenoh: the wire protocol `mimic-bridge` serves and the client
//! side of it ([`RemoteLink`], used by [`crate::ipc::DaemonClient::connect_remote`]).
//!
//! A bridge exposes one instance on the key expressions of its iceoryx2 services
//! ([`mimic_shm_schema::service_name`]: `mimic/<instance>/skills`, `…/commands` as queryables,
//! `…/telemetry`, `…/events` as publications) plus `…/estop` (a queryable that pulls the
//! daemon's e-stop line) and `…/info` ([`BridgeInfo`], answered while the daemon is alive).
//! Messages travel as their shm-schema bytes ([`mimic_shm_schema::bytes`]) and are validated on
//! receipt with the schema's own `validate` functions, on both sides. A bridge that will not
//! forward a request answers with a Zenoh error reply carrying a [`Refusal`].
//!
//! Every session turns multicast scouting and gossip off and connects explicitly over TCP
//! ([`session_config`]): nothing is sent to a network the user did not name.

use std::time::{Duration, Instant};

use mimic_shm_schema::bytes::{read_boxed, wire_bytes, Plain};
use mimic_shm_schema::estop::EStopAck;
use mimic_shm_schema::{
    service_name, validate_instance, CommandKind, CommandRequest, CommandResponse, EventMsg,
    RejectCode, Service, SkillAck, SkillMessage, TelemetryMsg, PROTOCOL_VERSION,
};
use serde::{Deserialize, Serialize};
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;
use zenoh::{Session, Wait};

use crate::ipc::{ClientError, EStopReport};

/// The TCP port a bridge listens on unless told otherwise (Zenoh's own default).
pub const DEFAULT_PORT: u16 = 7447;

/// How many events a remote client buffers between polls (as the local events subscriber).
pub const EVENTS_BUFFER: usize = 1024;

/// The Zenoh key of `service` of `instance` (the iceoryx2 service's name).
pub fn service_key(instance: &str, service: Service) -> String {
    service_name(instance, service)
}

/// The e-stop queryable of `instance`: `mimic/<instance>/estop`.
pub fn estop_key(instance: &str) -> String {
    format!("mimic/{instance}/estop")
}

/// The bridge description queryable of `instance`: `mimic/<instance>/info`.
pub fn info_key(instance: &str) -> String {
    format!("mimic/{instance}/info")
}

/// What a session does on the network.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Role {
    /// A bridge: a peer that listens on `listen` and also connects to `connect` (a router).
    Bridge {
        /// Endpoints to listen on, e.g. `tcp/0.0.0.0:7447`.
        listen: Vec<String>,
        /// Endpoints to connect to, e.g. a router's `tcp/10.0.0.2:7447`.
        connect: Vec<String>,
    },
    /// A Zenoh router that bridges and clients connect to (`mimic-bridge --router-only`).
    Router {
        /// Endpoints to listen on.
        listen: Vec<String>,
    },
    /// A client: connects to `connect` (a bridge or a router) and listens on nothing.
    Client {
        /// Endpoints to connect to.
        connect: Vec<String>,
    },
}

/// A Zenoh configuration for `role`: explicit TCP endpoints, multicast scouting and gossip off.
pub fn session_config(role: &Role) -> Result<zenoh::Config, ClientError> {
    let mut config = zenoh::Config::default();
    let (mode, listen, connect) = match role {
        Role::Bridge { listen, connect } => ("peer", listen.as_slice(), connect.as_slice()),
        Role::Router { listen } => ("router", listen.as_slice(), &[][..]),
        Role::Client { connect } => ("client", &[][..], connect.as_slice()),
    };
    for e in listen.iter().chain(connect) {
        if !e.starts_with("tcp/") {
            return Err(ClientError::Ipc(format!(
                "endpoint {e:?}: only TCP endpoints are built in (tcp/HOST:PORT)"
            )));
        }
    }
    let json = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    let settings = [
        ("mode", format!("{mode:?}")),
        ("scouting/multicast/enabled", "false".into()),
        ("scouting/gossip/enabled", "false".into()),
        ("listen/endpoints", json(listen)),
        ("connect/endpoints", json(connect)),
    ];
    for (key, value) in settings {
        config
            .insert_json5(key, &value)
            .map_err(|e| ClientError::Ipc(format!("zenoh configuration {key}: {e}")))?;
    }
    Ok(config)
}

/// Opens a Zenoh session for `role`.
pub fn open_session(role: &Role) -> Result<Session, ClientError> {
    zenoh::open(session_config(role)?)
        .wait()
        .map_err(|e| ClientError::Ipc(format!("zenoh: {e}")))
}

/// Why a bridge did not forward a request (the payload of its error reply, JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "refused", rename_all = "snake_case")]
pub enum Refusal {
    /// The bridge is read-only (started without `--allow-commands`).
    ReadOnly {
        /// The instance.
        instance: String,
        /// What was asked, e.g. "run".
        what: String,
    },
    /// The message failed its validation on the bridge (the daemon's rules).
    Rejected {
        /// [`RejectCode`] as `u32`.
        code: u32,
        /// The sentence.
        detail: String,
    },
    /// The bridge's daemon is not running.
    NoDaemon {
        /// The instance.
        instance: String,
    },
    /// The bridge could not talk to its daemon.
    Failed {
        /// The bridge's sentence.
        detail: String,
    },
}

impl Refusal {
    /// The refusal as the client error the same failure gives locally.
    pub fn into_error(self) -> ClientError {
        match self {
            Refusal::ReadOnly { instance, what } => ClientError::PermissionDenied(format!(
                "the bridge of instance {instance:?} is read-only: {what} needs command rights (start mimic-bridge with --allow-commands)"
            )),
            Refusal::Rejected { code, detail } => ClientError::Rejected {
                code: RejectCode::from_u32(code),
                detail,
            },
            Refusal::NoDaemon { instance } => ClientError::NoDaemon { instance },
            Refusal::Failed { detail } => ClientError::Ipc(format!("bridge: {detail}")),
        }
    }

    /// The JSON payload of the error reply.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_else(|_| "{}".into())
    }
}

/// What a bridge says about itself (`mimic/<instance>/info`, JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BridgeInfo {
    /// [`PROTOCOL_VERSION`] of the bridge's messages.
    pub protocol_version: u32,
    /// The instance it serves.
    pub instance: String,
    /// Whether it forwards commands that move the arm or change the daemon.
    pub allow_commands: bool,
    /// The bridge forwards every `telemetry_every`-th tick (the tick number a multiple of it).
    pub telemetry_every: u64,
}

/// Commands a read-only bridge forwards: queries, and the stops (which only bring the arm to
/// rest). Everything else, including kinds this build does not know, needs `--allow-commands`.
pub fn allowed_read_only(kind: u32) -> bool {
    matches!(
        CommandKind::from_u32(kind),
        Some(
            CommandKind::Status
                | CommandKind::Skills
                | CommandKind::Ping
                | CommandKind::Window
                | CommandKind::Ik
                | CommandKind::Stop
                | CommandKind::EStop
        )
    )
}

/// Bytes of an e-stop acknowledgement on the wire: tick, stamp, state before, state, run id,
/// each a little-endian `u64`.
pub const ESTOP_ACK_LEN: usize = 40;

/// An e-stop acknowledgement as bytes.
pub fn estop_ack_bytes(ack: &EStopAck) -> [u8; ESTOP_ACK_LEN] {
    let mut out = [0u8; ESTOP_ACK_LEN];
    let words = [
        ack.tick,
        ack.stamp_ns,
        u64::from(ack.state_before),
        u64::from(ack.state),
        ack.run_id,
    ];
    for (chunk, w) in out.chunks_exact_mut(8).zip(words) {
        chunk.copy_from_slice(&w.to_le_bytes());
    }
    out
}

/// An e-stop acknowledgement from bytes; `None` unless exactly [`ESTOP_ACK_LEN`] bytes with
/// states that fit a `u32`.
pub fn estop_ack_from(bytes: &[u8]) -> Option<EStopAck> {
    if bytes.len() != ESTOP_ACK_LEN {
        return None;
    }
    let w = |i: usize| {
        let mut b = [0u8; 8];
        b.copy_from_slice(&bytes[8 * i..8 * i + 8]);
        u64::from_le_bytes(b)
    };
    Some(EStopAck {
        tick: w(0),
        stamp_ns: w(1),
        state_before: u32::try_from(w(2)).ok()?,
        state: u32::try_from(w(3)).ok()?,
        run_id: w(4),
    })
}

/// A message out of received bytes, validated as a local peer validates it.
pub fn decode<T: Plain>(
    bytes: &[u8],
    validate: impl FnOnce(&T) -> Result<(), mimic_shm_schema::SchemaError>,
) -> Result<Box<T>, ClientError> {
    let msg = read_boxed::<T>(bytes)?;
    validate(&msg)?;
    Ok(msg)
}

/// The client end of a bridge: one Zenoh session to it.
pub struct RemoteLink {
    session: Session,
    instance: String,
    endpoint: String,
    info: BridgeInfo,
    events: Option<Subscriber<FifoChannelHandler<Sample>>>,
}

/// A remote telemetry stream: every `telemetry_every`-th tick, as the bridge forwards it.
pub struct RemoteTelemetry {
    sub: Subscriber<FifoChannelHandler<Sample>>,
}

impl RemoteTelemetry {
    /// The next received sample, if any (never blocks).
    pub fn try_recv(&self) -> Result<Option<TelemetryMsg>, ClientError> {
        match self.sub.try_recv() {
            Ok(Some(s)) => Ok(Some(*decode::<TelemetryMsg>(
                &s.payload().to_bytes(),
                TelemetryMsg::validate,
            )?)),
            Ok(None) => Ok(None),
            Err(e) => Err(ClientError::Ipc(format!("zenoh telemetry: {e}"))),
        }
    }
}

impl RemoteLink {
    /// Connects to the bridge of `instance` at `endpoint` (`tcp/HOST:PORT`), waiting up to
    /// `timeout` for its answer; with `events`, events are buffered from now on.
    pub fn connect(
        endpoint: &str,
        instance: &str,
        events: bool,
        timeout: Duration,
    ) -> Result<RemoteLink, ClientError> {
        validate_instance(instance)?;
        let no_bridge = || ClientError::NoBridge {
            endpoint: endpoint.to_string(),
            instance: instance.to_string(),
        };
        let deadline = Instant::now() + timeout;
        // A bridge that is starting does not listen yet: try again until the timeout.
        let session = loop {
            match open_session(&Role::Client {
                connect: vec![endpoint.to_string()],
            }) {
                Ok(s) => break s,
                Err(_) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(20))
                }
                Err(_) => return Err(no_bridge()),
            }
        };
        // Subscribe before asking, so no event between the answer and the subscription is lost.
        let events = if events {
            Some(
                session
                    .declare_subscriber(service_key(instance, Service::Events))
                    .with(zenoh::handlers::FifoChannel::new(EVENTS_BUFFER))
                    .wait()
                    .map_err(|e| ClientError::Ipc(format!("zenoh events subscriber: {e}")))?,
            )
        } else {
            None
        };
        let info = loop {
            match query_info(&session, instance, timeout) {
                Ok(info) => break info,
                Err(ClientError::NoBridge { .. }) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(20))
                }
                Err(ClientError::NoBridge { .. }) => return Err(no_bridge()),
                Err(e) => return Err(e),
            }
        };
        if info.protocol_version != PROTOCOL_VERSION {
            return Err(mimic_shm_schema::SchemaError::VersionMismatch {
                got: info.protocol_version,
                expected: PROTOCOL_VERSION,
            }
            .into());
        }
        Ok(RemoteLink {
            session,
            instance: instance.to_string(),
            endpoint: endpoint.to_string(),
            info,
            events,
        })
    }

    /// What the bridge said about itself when connecting.
    pub fn info(&self) -> &BridgeInfo {
        &self.info
    }

    /// The endpoint this link connected to.
    pub fn endpoint(&self) -> &str {
        &self.endpoint
    }

    /// Sends `bytes` to queryable `key` and returns the bytes of the one reply, or the bridge's
    /// refusal as the matching error.
    fn ask(
        &self,
        key: &str,
        bytes: &[u8],
        what: &'static str,
        timeout: Duration,
    ) -> Result<Vec<u8>, ClientError> {
        ask(&self.session, key, bytes, timeout).and_then(|r| {
            r.ok_or_else(|| {
                if self.alive() {
                    ClientError::Timeout {
                        instance: self.instance.clone(),
                        what,
                        timeout,
                    }
                } else {
                    ClientError::NoBridge {
                        endpoint: self.endpoint.clone(),
                        instance: self.instance.clone(),
                    }
                }
            })
        })
    }

    /// Sends a command and returns the daemon's response (validated), accepted or not.
    pub fn command(
        &self,
        req: &CommandRequest,
        timeout: Duration,
    ) -> Result<CommandResponse, ClientError> {
        let key = service_key(&self.instance, Service::Commands);
        let bytes = self.ask(&key, wire_bytes(req), "command", timeout)?;
        Ok(*decode::<CommandResponse>(
            &bytes,
            CommandResponse::validate,
        )?)
    }

    /// Pushes a skill message and returns the daemon's ack (validated), accepted or not.
    pub fn push(&self, msg: &SkillMessage, timeout: Duration) -> Result<SkillAck, ClientError> {
        let key = service_key(&self.instance, Service::Skills);
        let bytes = self.ask(&key, wire_bytes(msg), "push", timeout)?;
        Ok(*decode::<SkillAck>(&bytes, SkillAck::validate)?)
    }

    /// The next event, if any (never blocks).
    pub fn try_event(&self) -> Result<Option<EventMsg>, ClientError> {
        let events = self
            .events
            .as_ref()
            .ok_or(ClientError::NotOpened("events"))?;
        match events.try_recv() {
            Ok(Some(s)) => Ok(Some(*decode::<EventMsg>(
                &s.payload().to_bytes(),
                EventMsg::validate,
            )?)),
            Ok(None) => Ok(None),
            Err(e) => Err(ClientError::Ipc(format!("zenoh events: {e}"))),
        }
    }

    /// Subscribes to the bridge's telemetry (`buffer` samples between polls).
    pub fn subscribe_telemetry(&self, buffer: usize) -> Result<RemoteTelemetry, ClientError> {
        let sub = self
            .session
            .declare_subscriber(service_key(&self.instance, Service::Telemetry))
            .with(zenoh::handlers::FifoChannel::new(buffer.max(1)))
            .wait()
            .map_err(|e| ClientError::Ipc(format!("zenoh telemetry subscriber: {e}")))?;
        Ok(RemoteTelemetry { sub })
    }

    /// Whether the bridge answers and its daemon is alive (the bridge answers the `info` query
    /// only then).
    pub fn alive(&self) -> bool {
        query_info(&self.session, &self.instance, Duration::from_millis(500)).is_ok()
    }

    /// E-stop through the bridge, which pulls the daemon's e-stop line; the report's
    /// `acknowledged_after_s` is the whole round trip.
    pub fn estop(&self, timeout: Duration) -> Result<EStopReport, ClientError> {
        let sent = Instant::now();
        let bytes = self.ask(&estop_key(&self.instance), &[], "e-stop", timeout)?;
        let ack = estop_ack_from(&bytes).ok_or_else(|| {
            ClientError::Ipc(format!(
                "bridge: an e-stop acknowledgement is {ESTOP_ACK_LEN} bytes, got {}",
                bytes.len()
            ))
        })?;
        Ok(EStopReport::from_ack(&ack, sent.elapsed()))
    }
}

/// One query: `Ok(Some(bytes))` for a reply, `Ok(None)` when nobody answered in `timeout`,
/// the refusal's error for an error reply.
fn ask(
    session: &Session,
    key: &str,
    bytes: &[u8],
    timeout: Duration,
) -> Result<Option<Vec<u8>>, ClientError> {
    let replies = session
        .get(key)
        .payload(bytes.to_vec())
        .timeout(timeout)
        .wait()
        .map_err(|e| ClientError::Ipc(format!("zenoh query {key}: {e}")))?;
    match replies.recv() {
        Ok(reply) => match reply.into_result() {
            Ok(sample) => Ok(Some(sample.payload().to_bytes().into_owned())),
            Err(err) => {
                let text = err.payload().to_bytes();
                Err(match serde_json::from_slice::<Refusal>(&text) {
                    Ok(refusal) => refusal.into_error(),
                    Err(_) => {
                        ClientError::Ipc(format!("bridge: {}", String::from_utf8_lossy(&text)))
                    }
                })
            }
        },
        // The channel closes when the query times out without replies.
        Err(_) => Ok(None),
    }
}

fn query_info(
    session: &Session,
    instance: &str,
    timeout: Duration,
) -> Result<BridgeInfo, ClientError> {
    let bytes =
        ask(session, &info_key(instance), &[], timeout)?.ok_or_else(|| ClientError::NoBridge {
            endpoint: String::new(),
            instance: instance.to_string(),
        })?;
    serde_json::from_slice(&bytes)
        .map_err(|e| ClientError::Ipc(format!("bridge: its description is not JSON: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_session_names_its_endpoints_and_scouts_nothing() {
        let c = session_config(&Role::Client {
            connect: vec!["tcp/127.0.0.1:7447".into()],
        })
        .unwrap();
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert_eq!(c.get_json("scouting/gossip/enabled").unwrap(), "false");
        assert_eq!(c.get_json("mode").unwrap(), "\"client\"");
        assert!(c
            .get_json("connect/endpoints")
            .unwrap()
            .contains("127.0.0.1:7447"));
        let e = session_config(&Role::Client {
            connect: vec!["udp/127.0.0.1:7447".into()],
        })
        .err()
        .unwrap()
        .to_string();
        assert!(e.contains("only TCP"), "{e}");
    }

    #[test]
    fn a_read_only_bridge_forwards_queries_and_stops_but_nothing_that_moves_or_is_unknown() {
        for k in [CommandKind::Status, CommandKind::Stop, CommandKind::EStop] {
            assert!(allowed_read_only(k as u32), "{k:?}");
        }
        for k in [
            CommandKind::Run,
            CommandKind::Move,
            CommandKind::Gripper,
            CommandKind::Forget,
            CommandKind::ResetWindow,
        ] {
            assert!(!allowed_read_only(k as u32), "{k:?}");
        }
        assert!(!allowed_read_only(999));
    }

    #[test]
    fn an_estop_ack_survives_its_bytes() {
        let ack = EStopAck {
            tick: 12345,
            stamp_ns: 987654321,
            state_before: 3,
            state: 7,
            run_id: 42,
        };
        assert_eq!(estop_ack_from(&estop_ack_bytes(&ack)), Some(ack));
        assert_eq!(estop_ack_from(&[0; 39]), None);
    }

    #[test]
    fn refusals_become_the_local_errors() {
        let r = Refusal::ReadOnly {
            instance: "arm".into(),
            what: "run".into(),
        };
        let back: Refusal = serde_json::from_str(&r.to_json()).unwrap();
        assert!(
            matches!(back.into_error(), ClientError::PermissionDenied(m) if m.contains("--allow-commands"))
        );
    }
}
