//! The global IK on random reachable poses: success rate within 1 mm / 0.01 rad inside the
//! limits, and time per solve (p50, p99, max), beside the loop's local solve from the same seed
//! (`Ik::solve`, 500 iterations, what `mimic ik` answered with before) and a set of unreachable
//! poses (how long "unreachable" takes).
//!
//! Poses are the TCP poses of configurations drawn uniformly inside the joint limits less the
//! loop's margin (SplitMix64, seeded), solved from `home`. `--write-poses FILE` writes them as
//! CSV (`q1..q7,x,y,z,qw,qx,qy,qz`) for the peer library (`bench/run_ik_compare.sh` runs the
//! Python `mink` on the same file in the same run); `--json` prints the figures as JSON; `--config '{"max_attempts": 32}'` overrides fields of
//! the solver's configuration.
//!
//! Run: `cargo bench -p mimic-daemon --bench global_ik [-- --poses N --seed S --write-poses F --json]`.

use mimic_daemon::global_ik::SplitMix64;
use std::io::Write;
use std::time::Instant;

use mimic_daemon::global_ik::{GlobalIk, GlobalIkConfig, Tolerance};
use mimic_daemon::ik::{Ik, IkConfig};
use mimic_sim::panda::{self, Arm, Vector7};
use mimic_sim::{scene_path, Data, Model};
use nalgebra::{UnitQuaternion, Vector3};

/// Success: within 1 mm and 0.01 rad.
const TOL: Tolerance = Tolerance {
    pos_m: 1e-3,
    rot_rad: 1e-2,
};

struct Args {
    poses: usize,
    seed: u64,
    write_poses: Option<String>,
    json: bool,
    config: Option<String>,
}

/// The default configuration with the fields of the JSON object `overrides` replaced.
fn config(overrides: Option<&str>) -> GlobalIkConfig {
    let mut v = serde_json::to_value(GlobalIkConfig::default()).expect("config");
    if let Some(text) = overrides {
        let o: serde_json::Value = serde_json::from_str(text).expect("--config: a JSON object");
        for (k, x) in o.as_object().expect("--config: a JSON object") {
            v[k] = x.clone();
        }
    }
    serde_json::from_value(v).expect("--config: fields of GlobalIkConfig")
}

fn args() -> Args {
    let mut a = Args {
        poses: 1000,
        seed: 2024,
        write_poses: None,
        json: false,
        config: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(s) = it.next() {
        match s.as_str() {
            "--poses" => a.poses = it.next().and_then(|v| v.parse().ok()).expect("--poses N"),
            "--seed" => a.seed = it.next().and_then(|v| v.parse().ok()).expect("--seed S"),
            "--write-poses" => a.write_poses = Some(it.next().expect("--write-poses FILE")),
            "--json" => a.json = true,
            "--config" => a.config = Some(it.next().expect("--config JSON")),
            // What `cargo bench` passes to every bench binary.
            "--bench" => {}
            other => panic!("unknown argument {other:?}"),
        }
    }
    a
}

struct Figures {
    solved: usize,
    total: usize,
    ms: Vec<f64>,
}

impl Figures {
    fn percentile(&self, p: f64) -> f64 {
        let mut v = self.ms.clone();
        v.sort_by(f64::total_cmp);
        v[((v.len() - 1) as f64 * p).round() as usize]
    }
    fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "solved": self.solved, "total": self.total,
            "success_rate": self.solved as f64 / self.total as f64,
            "p50_ms": self.percentile(0.5), "p99_ms": self.percentile(0.99),
            "max_ms": self.percentile(1.0),
        })
    }
    fn line(&self, what: &str) -> String {
        format!(
            "  {what:34} {:4}/{:4} solved ({:6.2} %)  p50 {:7.3} ms  p99 {:7.3} ms  max {:7.3} ms",
            self.solved,
            self.total,
            100.0 * self.solved as f64 / self.total as f64,
            self.percentile(0.5),
            self.percentile(0.99),
            self.percentile(1.0)
        )
    }
}

fn main() {
    let a = args();
    let m = Model::from_xml(scene_path("panda").expect("scene")).expect("model");
    let mut d = Data::new(&m).expect("data");
    let arm = Arm::new(&m).expect("arm");
    let gcfg = config(a.config.as_deref());
    let mut global = GlobalIk::new(&m, &arm, gcfg, None);
    let mut local = Ik::new(&m, &arm, IkConfig::default());
    let limits = *global.limits();
    let margin = gcfg.limit_margin_rad;
    let home = Vector7::from(panda::HOME_Q);

    let mut rng = SplitMix64(a.seed);
    let mut poses: Vec<(Vector7, Vector3<f64>, UnitQuaternion<f64>)> = Vec::new();
    for _ in 0..a.poses {
        let q = Vector7::from_fn(|i, _| {
            let (lo, hi) = (limits.q_min[i] + margin, limits.q_max[i] - margin);
            lo + (hi - lo) * rng.unit()
        });
        let (p, r) = arm.tcp_pose_at(&m, &mut d, &q);
        poses.push((q, p, r));
    }
    if let Some(path) = &a.write_poses {
        let mut f = std::fs::File::create(path).expect("pose file");
        writeln!(f, "q1,q2,q3,q4,q5,q6,q7,x,y,z,qw,qx,qy,qz").expect("write");
        for (q, p, r) in &poses {
            let c = r.coords; // (i, j, k, w)
            let v: Vec<String> = q
                .iter()
                .chain(p.iter())
                .chain([c.w, c.x, c.y, c.z].iter())
                .map(|x| format!("{x:?}"))
                .collect();
            writeln!(f, "{}", v.join(",")).expect("write");
        }
    }

    let inside = |q: &Vector7| limits.first_position_violation(q, 0.0).is_none();
    let mut ours = Figures {
        solved: 0,
        total: poses.len(),
        ms: Vec::new(),
    };
    let mut old = Figures {
        solved: 0,
        total: poses.len(),
        ms: Vec::new(),
    };
    let (mut attempts_max, mut attempts, mut iterations) = (0, 0, 0);
    for (_, p, r) in &poses {
        let t = Instant::now();
        let out = global.solve(&m, &mut d, p, r, &home, TOL);
        ours.ms.push(t.elapsed().as_secs_f64() * 1e3);
        attempts_max = attempts_max.max(out.attempts);
        attempts += out.attempts;
        iterations += out.iterations;
        let (p2, r2) = arm.tcp_pose_at(&m, &mut d, &out.q);
        if out.reached && TOL.accepts((p2 - p).norm(), r2.angle_to(r)) && inside(&out.q) {
            ours.solved += 1;
        }
        let t = Instant::now();
        let out = local.solve(&m, &mut d, p, r, &home, 500);
        old.ms.push(t.elapsed().as_secs_f64() * 1e3);
        if TOL.accepts(out.residual_pos_m, out.residual_rot_rad) && inside(&out.q) {
            old.solved += 1;
        }
    }
    // Unreachable: beyond the arm's reach (about 0.855 m from the shoulder), in every direction.
    let mut unreachable = Figures {
        solved: 0,
        total: 0,
        ms: Vec::new(),
    };
    let mut rng = SplitMix64(a.seed ^ 0xdead_beef);
    for _ in 0..50 {
        let dir = Vector3::new(rng.unit() - 0.5, rng.unit() - 0.5, rng.unit() - 0.5).normalize();
        let p = Vector3::new(0.0, 0.0, 0.333) + dir * (1.2 + rng.unit());
        let r = UnitQuaternion::from_scaled_axis(Vector3::new(rng.unit(), rng.unit(), 0.0));
        let t = Instant::now();
        let out = global.solve(&m, &mut d, &p, &r, &home, TOL);
        unreachable.ms.push(t.elapsed().as_secs_f64() * 1e3);
        unreachable.total += 1;
        if !out.reached {
            unreachable.solved += 1;
        }
    }
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "poses": a.poses, "seed": a.seed, "tolerance": {"pos_m": TOL.pos_m, "rot_rad": TOL.rot_rad},
                "global": ours.json(), "local_500": old.json(), "unreachable_reported": unreachable.json(),
                "max_attempts_used": attempts_max, "config": gcfg, "seed_q": panda::HOME_Q,
            })
        );
    } else {
        println!(
            "IK on {} random reachable poses from home (seed {}), success within 1 mm / 0.01 rad inside the limits:",
            a.poses, a.seed
        );
        println!("{}", ours.line("global (restarts, box LM)"));
        println!("{}", old.line("local Ik::solve, 500 iterations"));
        println!("{}", unreachable.line("unreachable → reported unreachable"));
        println!(
            "  attempts per reachable pose: mean {:.2}, most {attempts_max}; iterations per attempt: mean {:.1}",
            f64::from(attempts) / poses.len() as f64,
            f64::from(iterations) / f64::from(attempts)
        );
    }
}
