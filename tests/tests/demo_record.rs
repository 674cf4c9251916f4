//! `mimic demo lasa --record`: one MCAP file per skill run, holding every tick of the run
//! (approach, execution, hold) on simulated time, the skill's band, and the run's result.

mod daemon_common;

use daemon_common::*;
use mimic_mcap::message::{Log, SceneUpdate, Telemetry};
use mimic_mcap::Channel;

#[test]
fn the_lasa_demo_records_its_run_to_mcap() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("lasa");
    let instance = unique_instance("demo-record");
    let o = mimic(&instance)
        .args([
            "--json", "demo", "lasa", "--shape", "Angle", "--record", "--out",
        ])
        .arg(&out)
        .output()
        .expect("running mimic demo lasa");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON report");
    let files = report["recordings"].as_array().expect("recordings");
    assert_eq!(files.len(), 1, "one run, one recording: {files:?}");
    let path = std::path::PathBuf::from(files[0].as_str().expect("a path"));
    assert!(path.starts_with(out.join("runs")));
    let row = &report["shapes"][0];

    let bytes = std::fs::read(&path).expect("the recording");
    let summary = mcap::Summary::read(&bytes)
        .expect("summary")
        .expect("present");
    assert_eq!(summary.channels.len(), Channel::ALL.len());
    let mut telemetry: Vec<(u64, Telemetry)> = Vec::new();
    let (mut counts, mut logs, mut scenes) = (
        std::collections::BTreeMap::<String, usize>::new(),
        Vec::<Log>::new(),
        Vec::<SceneUpdate>::new(),
    );
    for m in mcap::MessageStream::new(&bytes).expect("MCAP") {
        let m = m.expect("message");
        *counts.entry(m.channel.topic.clone()).or_default() += 1;
        match m.channel.topic.as_str() {
            "/telemetry" => telemetry.push((
                m.log_time,
                serde_json::from_slice(&m.data).expect("Telemetry"),
            )),
            "/events" => logs.push(serde_json::from_slice(&m.data).expect("Log")),
            "/promp" => scenes.push(serde_json::from_slice(&m.data).expect("SceneUpdate")),
            _ => {}
        }
    }
    let n = telemetry.len();
    for c in Channel::PER_TICK {
        assert_eq!(counts[c.topic()], n, "{}", c.topic());
    }
    // Every tick of the run, consecutive, on simulated time (tick k ends at (k + 1) ms).
    let run_id = telemetry[0].1.run_id;
    assert!(telemetry.iter().all(|(_, m)| m.run_id == run_id));
    for w in telemetry.windows(2) {
        assert_eq!(w[1].1.tick, w[0].1.tick + 1, "ticks are consecutive");
    }
    for (t, m) in &telemetry {
        assert_eq!(*t, (m.tick + 1) * 1_000_000);
    }
    // The executing ticks are the run's duration at 1 ms per tick, as the report measured it.
    let executing = telemetry
        .iter()
        .filter(|(_, m)| m.state == "executing")
        .count();
    let duration = row["duration_s"].as_f64().expect("duration");
    assert_eq!(
        executing as f64,
        (duration * 1e3).round(),
        "executing ticks"
    );
    assert!(n > executing, "the approach is recorded too");
    // The band of the skill that ran, and the run's result with the report's telemetry hash.
    assert_eq!(
        scenes[0].entities[0].id,
        row["skill"].as_str().expect("skill")
    );
    let hash = row["telemetry_hash"].as_str().expect("hash");
    assert!(
        logs.iter().any(
            |l| l.message.starts_with(&format!("finished run {run_id} "))
                && l.message.contains(hash)
        ),
        "{logs:?}"
    );
}
