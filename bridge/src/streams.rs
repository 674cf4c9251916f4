//! Telemetry (downsampled) and events from the daemon to Zenoh, on their own thread and their
//! own daemon connection, so a slow request never holds them up.

use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use mimic_client::ipc::{DaemonClient, Ports, Target};
use mimic_client::remote::service_key;
use mimic_shm_schema::bytes::wire_bytes;
use mimic_shm_schema::{qos, Service};
use zenoh::qos::CongestionControl;
use zenoh::{Session, Wait};

/// How long the thread naps when nothing is waiting (the loop publishes once per ms).
const IDLE_PAUSE: Duration = Duration::from_micros(100);

/// Starts the thread; it connects before returning, so its errors are the caller's.
pub fn spawn(
    target: Target,
    session: Session,
    telemetry_every: u64,
    stop: &'static AtomicBool,
) -> anyhow::Result<JoinHandle<()>> {
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Result<(), String>>();
    let handle = std::thread::Builder::new()
        .name("streams".into())
        .spawn(move || {
            let setup = || -> Result<_, String> {
                let client = DaemonClient::connect_to(
                    &target,
                    Ports::TELEMETRY.with_events(),
                    super::DAEMON_WAIT,
                )
                .map_err(|e| e.to_string())?;
                let stream = client
                    .subscribe_telemetry(qos::TELEMETRY_BUFFER)
                    .map_err(|e| e.to_string())?;
                let instance = &target.instance;
                // Telemetry: newest first, never blocking (a slow link drops samples, it does
                // not slow the bridge); events: reliable, never dropped.
                let telemetry = session
                    .declare_publisher(service_key(instance, Service::Telemetry))
                    .congestion_control(CongestionControl::Drop)
                    .express(true)
                    .wait()
                    .map_err(|e| e.to_string())?;
                let events = session
                    .declare_publisher(service_key(instance, Service::Events))
                    .congestion_control(CongestionControl::Block)
                    .express(true)
                    .wait()
                    .map_err(|e| e.to_string())?;
                Ok((client, stream, telemetry, events))
            };
            let (client, stream, telemetry, events) = match setup() {
                Ok(parts) => {
                    let _ = ready_tx.send(Ok(()));
                    parts
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                    return;
                }
            };
            while !stop.load(Ordering::Relaxed) {
                let mut idle = true;
                while let Ok(Some(ev)) = client.try_event() {
                    idle = false;
                    let _ = events.put(wire_bytes(&ev).to_vec()).wait();
                }
                while let Ok(Some(t)) = stream.try_recv() {
                    idle = false;
                    if t.tick % telemetry_every == 0 {
                        let _ = telemetry.put(wire_bytes(&t).to_vec()).wait();
                    }
                }
                if idle {
                    std::thread::sleep(IDLE_PAUSE);
                }
            }
        })?;
    match ready_rx.recv() {
        Ok(Ok(())) => Ok(handle),
        Ok(Err(e)) => anyhow::bail!("telemetry and events: {e}"),
        Err(_) => anyhow::bail!("telemetry and events: the thread ended"),
    }
}
