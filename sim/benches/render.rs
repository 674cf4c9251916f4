//! `cargo bench -p mimic-sim --bench render`: milliseconds per offscreen frame of the digits
//! scene (render and read back), per size and quality, with and without depth and decor, and
//! the one-off cost of making the renderer. Software Mesa uses every core it is given, so on a
//! loaded machine the figures vary with the load; the frame counts are small on purpose.
//!
//! Environment: `MIMIC_BENCH_FRAMES` (default 60).

use std::time::Instant;

use mimic_sim::render::{Decor, Quality, RenderSettings, Renderer};
use mimic_sim::{forward, panda, scene_path, Data, Model};

fn main() {
    let frames: usize = std::env::var("MIMIC_BENCH_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .filter(|&v| v > 0)
        .unwrap_or(60);
    let m = Model::from_xml(scene_path("digits").expect("scene")).expect("model");
    let mut d = Data::new(&m).expect("data");
    d.reset_keyframe(&m, panda::HOME_KEY).expect("home");
    forward(&m, &mut d).expect("forward");
    let arm = panda::Arm::new(&m).expect("arm");
    // A 0.3 m circle on the sheet: about a digit's length of path.
    let circle: Vec<[f64; 3]> = (0..=2000)
        .map(|k| {
            let a = k as f64 / 2000.0 * std::f64::consts::TAU;
            [0.5 + 0.05 * a.cos(), 0.05 * a.sin(), 0.0002]
        })
        .collect();
    let decor = [Decor::Path {
        points: &circle,
        width_px: 3.0,
        rgba: [0.1, 0.35, 0.95, 1.0],
    }];
    println!("frames per case: {frames}");
    for (w, h) in [(640, 480), (1280, 720)] {
        for quality in [Quality::Fast, Quality::Shadows] {
            for depth in [false, true] {
                for with_decor in [false, true] {
                    let t0 = Instant::now();
                    let mut r = Renderer::new(
                        &m,
                        RenderSettings {
                            width: w,
                            height: h,
                            quality,
                            depth,
                        },
                    )
                    .expect("renderer");
                    let setup_ms = t0.elapsed().as_secs_f64() * 1e3;
                    let dec: &[Decor] = if with_decor { &decor } else { &[] };
                    r.render(&m, &mut d, dec, Some("warm-up")).expect("frame");
                    let q0 = arm.q(&d);
                    let t1 = Instant::now();
                    for k in 0..frames {
                        let mut q = q0;
                        q[0] += 0.3 * (k as f64 / frames as f64);
                        arm.set_q(&mut d, &q);
                        r.render(&m, &mut d, dec, Some("t = 0.00 s"))
                            .expect("frame");
                    }
                    let ms = t1.elapsed().as_secs_f64() * 1e3 / frames as f64;
                    println!(
                        "{w}x{h} {quality:?} depth={depth} decor={with_decor}: {ms:.1} ms/frame ({:.0} frames/s), renderer made in {setup_ms:.0} ms",
                        1e3 / ms
                    );
                }
            }
        }
    }
}
