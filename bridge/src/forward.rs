//! Requests from remote clients to the daemon: decoded from their shm-schema bytes, validated
//! as the daemon validates them (a message that fails is answered with the rejection the daemon
//! would send), checked against the bridge's rights, forwarded through the bridge's own
//! iceoryx2 ports, and answered with the daemon's response bytes.

use std::time::Duration;

use mimic_client::ipc::{emergency_stop_ack, ClientError, DaemonClient, Target};
use mimic_client::remote::{allowed_read_only, estop_ack_bytes, Refusal};
use mimic_shm_schema::bytes::{read_boxed, wire_bytes};
use mimic_shm_schema::{
    CommandKind, CommandRequest, CommandResponse, Name, SkillAck, SkillMessage,
};
use zenoh::query::Query;
use zenoh::Wait;

/// A request waiting for the forwarding thread.
pub enum Request {
    /// On the commands key.
    Command(Query),
    /// On the skills key.
    Skill(Query),
}

/// Owns the daemon ports the requests go through.
pub struct Forwarder {
    client: DaemonClient,
    allow_commands: bool,
    instance: String,
    scratch: Vec<f64>,
}

/// The refusal a failed local exchange is answered with.
fn refusal_of(e: ClientError) -> Refusal {
    match e {
        ClientError::Invalid(e) => Refusal::Rejected {
            code: e.code() as u32,
            detail: e.to_string(),
        },
        ClientError::Rejected { code, detail } => Refusal::Rejected {
            code: code as u32,
            detail,
        },
        ClientError::NoDaemon { instance } => Refusal::NoDaemon { instance },
        other => Refusal::Failed {
            detail: other.to_string(),
        },
    }
}

fn reply(q: &Query, bytes: &[u8]) {
    let _ = q.reply(q.key_expr().clone(), bytes.to_vec()).wait();
}

fn refuse(q: &Query, r: &Refusal) {
    let _ = q.reply_err(r.to_json()).wait();
}

fn payload(q: &Query) -> Vec<u8> {
    q.payload()
        .map(|p| p.to_bytes().into_owned())
        .unwrap_or_default()
}

impl Forwarder {
    /// A forwarder through `client`.
    pub fn new(client: DaemonClient, allow_commands: bool, instance: String) -> Forwarder {
        Forwarder {
            client,
            allow_commands,
            instance,
            scratch: Vec::new(),
        }
    }

    /// Answers one request.
    pub fn handle(&mut self, req: Request) {
        match req {
            Request::Command(q) => self.command(&q),
            Request::Skill(q) => self.skill(&q),
        }
    }

    fn read_only(&self, what: &str) -> Refusal {
        Refusal::ReadOnly {
            instance: self.instance.clone(),
            what: what.to_string(),
        }
    }

    fn command(&mut self, q: &Query) {
        // Refused as the daemon refuses what fails its validation: a rejected response.
        let req = match read_boxed::<CommandRequest>(&payload(q)) {
            Ok(r) => r,
            Err(e) => {
                let resp = CommandResponse::for_request(0, 0).reject(e.code(), &e.to_string());
                return reply(q, wire_bytes(&resp));
            }
        };
        if let Err(e) = req.validate() {
            let resp = CommandResponse::for_request(req.header.seq, req.kind)
                .reject(e.code(), &e.to_string());
            return reply(q, wire_bytes(&resp));
        }
        if !self.allow_commands && !allowed_read_only(req.kind) {
            let what = CommandKind::from_u32(req.kind).map_or_else(
                || format!("command {}", req.kind),
                |k| format!("{k:?}").to_lowercase(),
            );
            return refuse(q, &self.read_only(&what));
        }
        match self.client.command_raw(*req) {
            Ok(resp) => reply(q, wire_bytes(&resp)),
            Err(e) => refuse(q, &refusal_of(e)),
        }
    }

    fn skill(&mut self, q: &Query) {
        if !self.allow_commands {
            return refuse(q, &self.read_only("push"));
        }
        let msg = match read_boxed::<SkillMessage>(&payload(q)) {
            Ok(m) => m,
            Err(e) => {
                let ack = SkillAck::reject(0, Name::default(), e.code(), &e.to_string(), 0);
                return reply(q, wire_bytes(&ack));
            }
        };
        if let Err(e) = msg.validate_with(&mut self.scratch) {
            // The daemon's answer to the same message, but for the store's size, which only
            // the daemon knows (0 here).
            let ack = SkillAck::reject(msg.header.seq, msg.name, e.code(), &e.to_string(), 0);
            return reply(q, wire_bytes(&ack));
        }
        let forwarded = self.client.push_raw(|m| {
            let header = m.header;
            let used = msg.wire_len();
            // The used bytes only: the rest of the loaned message is already zero.
            // SAFETY: both are SkillMessages; `used` is at most its size.
            unsafe {
                core::ptr::copy_nonoverlapping(
                    (&*msg as *const SkillMessage).cast::<u8>(),
                    (m as *mut SkillMessage).cast::<u8>(),
                    used,
                );
            }
            m.header = header;
        });
        match forwarded {
            Ok(ack) => reply(q, wire_bytes(&ack)),
            Err(e) => refuse(q, &refusal_of(e)),
        }
    }
}

/// Answers an e-stop query: pulls the daemon's e-stop line and replies with its acknowledgement.
pub fn estop(target: &Target, q: &Query) {
    match emergency_stop_ack(target, Duration::ZERO) {
        Ok((ack, _)) => reply(q, &estop_ack_bytes(&ack)),
        Err(e) => refuse(q, &refusal_of(e)),
    }
}
