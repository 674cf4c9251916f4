//! What the demos measure and how they report it: per-skill rows, the Figure 5 sweep, the human
//! table and `report.json`.

use std::path::Path;

use anyhow::Context;
use mimic_promp::{metrics, Demo, FitOptions, ProMp};
use rayon::prelude::*;
use serde::Serialize;

use super::motion::Executed;
use super::skill::LearnedSkill;

/// Acceptance threshold on the tracking RMS (m).
pub const TRACKING_OK_M: f64 = 1e-3;
/// Acceptance threshold on the distance of the ProMP mean to the ground truth under the
/// pipeline's own timing (m): a check of the pose estimation, not of the shape.
pub const TRUTH_OK_M: f64 = 3e-3;
/// Acceptance threshold on the path-length ratio of the mean to the true paths (the learned
/// skill keeps the demonstrated size).
pub const SHAPE_LENGTH_RATIO_OK: f64 = 0.95;
/// Acceptance threshold on the shape RMS of the mean to the true paths' template (m).
pub const SHAPE_RMS_OK_M: f64 = 1.5e-3;

/// One drawn skill (a digit or a LASA shape), as printed and in `report.json`.
#[derive(Debug, Clone, Serialize)]
pub struct DrawRow {
    /// Digit (digits demo) — absent for LASA shapes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub digit: Option<u8>,
    /// Skill name.
    pub skill: String,
    /// Passed its acceptance checks.
    pub ok: bool,
    /// Why it failed (empty when ok).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub failures: Vec<String>,
    /// RMS distance between the ProMP target and the actual TCP while executing (m).
    pub tracking_rms_m: Option<f64>,
    /// Maximum of that distance (m).
    pub tracking_max_m: Option<f64>,
    /// RMS distance of the drawn path to the (shifted) ProMP mean on the sheet (m).
    pub drawn_to_mean_rms_m: Option<f64>,
    /// Length of the ProMP mean's x–y path over the average length of the generator's true TCP
    /// paths (whole recordings, placed like the demonstrations, no timing): 1 = the
    /// demonstrated size; absent without ground truth.
    pub path_length_ratio: Option<f64>,
    /// RMS distance of the mean's x–y path to the true paths' average shape, all resampled by
    /// arc length and centred (m); absent without ground truth.
    pub shape_rms_m: Option<f64>,
    /// RMS 3-D distance of the ProMP mean to the true TCP path pushed through the pipeline's
    /// own cleaning window, placement and time normalisation and averaged (m). It checks the
    /// pose estimation (depth, camera and table frame): the same timing shrinks both, so it is
    /// blind to the size and shape the averaging loses — not evidence of shape. Absent without
    /// ground truth.
    pub mean_to_truth_rms_m: Option<f64>,
    /// Executed duration (s, simulated).
    pub duration_s: Option<f64>,
    /// Deadline misses during the run.
    pub overruns: Option<u64>,
    /// Drawn samples (TCP within 1 mm of the sheet).
    pub drawn_samples: usize,
    /// Executing telemetry samples the client missed.
    pub telemetry_missed: u64,
    /// Where the skill was drawn: the run's offset (x, y, z) (m).
    pub offset_m: [f64; 3],
    /// Turn of the pen about its own axis relative to the demonstrated hand (rad): the robot
    /// holds the pen closest to its home orientation (absent when nothing was drawn).
    pub pen_turn_rad: Option<f64>,
    /// Reproduction error of the mean on the demonstrations (m).
    pub reproduction_error_m: f64,
    /// Log-likelihood per sample of the demonstrations.
    pub log_likelihood_per_sample: f64,
    /// Hash of the deterministic telemetry (hex).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub telemetry_hash: Option<String>,
}

impl DrawRow {
    /// The row of skill `s`, to be drawn at `offset_m`, before anything ran or was judged.
    pub fn new(s: &LearnedSkill, digit: Option<u8>, offset_m: [f64; 3]) -> DrawRow {
        DrawRow {
            digit,
            skill: s.name().to_string(),
            ok: false,
            failures: Vec::new(),
            tracking_rms_m: None,
            tracking_max_m: None,
            drawn_to_mean_rms_m: None,
            path_length_ratio: None,
            shape_rms_m: None,
            mean_to_truth_rms_m: None,
            duration_s: None,
            overruns: None,
            drawn_samples: 0,
            telemetry_missed: 0,
            offset_m,
            pen_turn_rad: None,
            reproduction_error_m: s.learned.metrics.reproduction_error_m,
            log_likelihood_per_sample: s.learned.metrics.log_likelihood_per_sample,
            telemetry_hash: None,
        }
    }

    /// Fills the execution fields from a run.
    pub fn set_executed(&mut self, ex: &Executed) {
        self.tracking_rms_m = Some(ex.result.tracking_rms_m);
        self.tracking_max_m = Some(ex.result.tracking_max_m);
        self.duration_s = Some(ex.result.duration_s);
        self.overruns = Some(ex.result.overruns);
        self.telemetry_missed = ex.missed;
        self.telemetry_hash = Some(ex.result.telemetry_hash.clone());
    }

    /// Applies the acceptance checks and decides `ok`: when the skill ran, tracking RMS ≤
    /// [`TRACKING_OK_M`] and something was drawn; when the ground truth is known, path-length
    /// ratio ≥ [`SHAPE_LENGTH_RATIO_OK`], shape RMS ≤ [`SHAPE_RMS_OK_M`] and mean to truth ≤
    /// [`TRUTH_OK_M`].
    pub fn judge(&mut self, executed: bool) {
        self.failures.clear();
        if executed {
            match self.tracking_rms_m {
                Some(t) if t <= TRACKING_OK_M => {}
                Some(t) => self.failures.push(format!(
                    "tracking RMS {:.3} mm > {:.1} mm",
                    t * 1e3,
                    TRACKING_OK_M * 1e3
                )),
                None => self.failures.push("did not run".into()),
            }
            if self.drawn_samples == 0 {
                self.failures
                    .push("nothing was drawn (the tip never touched the sheet)".into());
            }
        }
        if let Some(r) = self.path_length_ratio {
            if r.is_nan() || r < SHAPE_LENGTH_RATIO_OK {
                self.failures.push(format!(
                    "path-length ratio {r:.3} < {SHAPE_LENGTH_RATIO_OK} (the mean is smaller than the demonstrations)"
                ));
            }
        }
        if let Some(e) = self.shape_rms_m {
            if e.is_nan() || e > SHAPE_RMS_OK_M {
                self.failures.push(format!(
                    "shape RMS {:.2} mm > {:.1} mm",
                    e * 1e3,
                    SHAPE_RMS_OK_M * 1e3
                ));
            }
        }
        if let Some(m) = self.mean_to_truth_rms_m {
            if m > TRUTH_OK_M {
                self.failures.push(format!(
                    "mean to truth {:.2} mm > {:.1} mm",
                    m * 1e3,
                    TRUTH_OK_M * 1e3
                ));
            }
        }
        self.ok = self.failures.is_empty();
    }
}

/// Millimetres with 3 decimals, or `-`.
pub fn mm(v: Option<f64>) -> String {
    v.map_or_else(|| "-".into(), |v| format!("{:.3}", v * 1e3))
}

/// The human table of drawn skills.
pub fn draw_table(rows: &[DrawRow]) -> String {
    let mut s = format!(
        "{:<12} {:>4} {:>10} {:>10} {:>12} {:>7} {:>7} {:>12} {:>8} {:>8} {:>7}\n",
        "skill",
        "ok",
        "track rms",
        "track max",
        "drawn-mean",
        "length",
        "shape",
        "mean-truth",
        "time s",
        "overrun",
        "drawn"
    );
    s.push_str(&format!(
        "{:<12} {:>4} {:>10} {:>10} {:>12} {:>7} {:>7} {:>12} {:>8} {:>8} {:>7}\n",
        "", "", "mm", "mm", "rms mm", "ratio", "rms mm", "same timing", "", "", "samples"
    ));
    for r in rows {
        s.push_str(&format!(
            "{:<12} {:>4} {:>10} {:>10} {:>12} {:>7} {:>7} {:>12} {:>8} {:>8} {:>7}\n",
            r.skill,
            if r.ok { "yes" } else { "NO" },
            mm(r.tracking_rms_m),
            mm(r.tracking_max_m),
            mm(r.drawn_to_mean_rms_m),
            r.path_length_ratio
                .map_or_else(|| "-".into(), |v| format!("{v:.3}")),
            r.shape_rms_m
                .map_or_else(|| "-".into(), |v| format!("{:.2}", v * 1e3)),
            mm(r.mean_to_truth_rms_m),
            r.duration_s
                .map_or_else(|| "-".into(), |d| format!("{d:.2}")),
            r.overruns.map_or_else(|| "-".into(), |o| o.to_string()),
            r.drawn_samples,
        ));
        for f in &r.failures {
            s.push_str(&format!("    {}: {f}\n", r.skill));
        }
    }
    s
}

/// One point of the Figure 5 sweep: quality against the number of basis functions.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct SweepPoint {
    /// Basis functions per dimension.
    pub n_basis: usize,
    /// Mean over skills of the fit error with each demonstration's own weights (m).
    pub fit_error_m: f64,
    /// Mean over skills of the reproduction error of the mean (m).
    pub reproduction_error_m: f64,
    /// Mean over skills of the total log-likelihood of the demonstrations.
    pub log_likelihood: f64,
    /// Mean over skills of the log-likelihood per sample.
    pub log_likelihood_per_sample: f64,
}

/// Fits every skill's demonstrations with each basis count and averages the quality figures
/// (in parallel over counts × skills).
pub fn sweep(
    sets: &[&[Demo]],
    counts: &[usize],
    base: &FitOptions,
) -> anyhow::Result<Vec<SweepPoint>> {
    let jobs: Vec<(usize, usize)> = counts
        .iter()
        .flat_map(|&n| (0..sets.len()).map(move |s| (n, s)))
        .collect();
    let figures: Vec<(usize, [f64; 4])> = jobs
        .par_iter()
        .map(|&(n, s)| -> anyhow::Result<(usize, [f64; 4])> {
            let opts = FitOptions {
                n_basis: n,
                ..*base
            };
            let p = ProMp::fit(sets[s], &opts)
                .with_context(|| format!("fitting with {n} basis functions"))?;
            let m = metrics::evaluate(&p, sets[s], &opts)
                .with_context(|| format!("evaluating with {n} basis functions"))?;
            Ok((
                n,
                [
                    m.fit_error_m,
                    m.reproduction_error_m,
                    m.log_likelihood,
                    m.log_likelihood_per_sample,
                ],
            ))
        })
        .collect::<anyhow::Result<_>>()?;
    Ok(counts
        .iter()
        .map(|&n| {
            let of_n: Vec<_> = figures.iter().filter(|f| f.0 == n).collect();
            let k = of_n.len().max(1) as f64;
            let avg = |i: usize| of_n.iter().map(|f| f.1[i]).sum::<f64>() / k;
            SweepPoint {
                n_basis: n,
                fit_error_m: avg(0),
                reproduction_error_m: avg(1),
                log_likelihood: avg(2),
                log_likelihood_per_sample: avg(3),
            }
        })
        .collect())
}

/// Checks the demonstration count (≥ 2, when the demo takes one) and the basis count
/// (1..=`MAX_BASIS`); a bad value is a usage error (exit code 2).
pub fn check_counts(demos: Option<usize>, basis: usize) -> anyhow::Result<()> {
    let usage = |m: String| anyhow::Error::new(crate::exit::Exit::new(crate::exit::UNAVAILABLE, m));
    if let Some(n) = demos.filter(|&n| n < 2) {
        return Err(usage(format!(
            "--demos {n}: a ProMP needs at least 2 demonstrations (the paper uses 10)"
        )));
    }
    if basis == 0 || basis > mimic_promp::MAX_BASIS {
        return Err(usage(format!(
            "--basis {basis}: choose 1..={} basis functions",
            mimic_promp::MAX_BASIS
        )));
    }
    Ok(())
}

/// Parses a sweep range `FROM:TO:STEP` (inclusive), e.g. `4:30:2`.
pub fn parse_sweep(s: &str) -> Result<Vec<usize>, String> {
    let parts: Vec<&str> = s.split(':').collect();
    let num = |p: &str| {
        p.trim()
            .parse::<usize>()
            .map_err(|e| format!("--sweep {s:?}: {p:?} is not a whole number ({e})"))
    };
    let (a, b, c) = match parts.as_slice() {
        [a, b] => (num(a)?, num(b)?, 1),
        [a, b, c] => (num(a)?, num(b)?, num(c)?),
        _ => {
            return Err(format!(
                "--sweep {s:?}: expected FROM:TO or FROM:TO:STEP, e.g. 4:30:2"
            ))
        }
    };
    if a == 0 || b < a || c == 0 || b > mimic_promp::MAX_BASIS {
        return Err(format!(
            "--sweep {s:?}: need 1 ≤ FROM ≤ TO ≤ {} and STEP ≥ 1",
            mimic_promp::MAX_BASIS
        ));
    }
    Ok((a..=b).step_by(c).collect())
}

/// Prints the outcome: with `--json` exactly one JSON object on stdout (the report; on failure
/// the process then exits with the failure's code, so no second error object follows), else the
/// human summary; a failure becomes an error carrying its exit code.
pub fn emit(
    global: &crate::Global,
    report: &impl Serialize,
    human: impl FnOnce(),
    failure: Option<(i32, String)>,
) -> anyhow::Result<()> {
    if global.json {
        println!(
            "{}",
            serde_json::to_string(report).context("serialising the report")?
        );
        if let Some((code, msg)) = failure {
            eprintln!("mimic: error: {msg}");
            std::process::exit(code);
        }
        return Ok(());
    }
    human();
    match failure {
        Some((code, msg)) => Err(crate::exit::Exit::new(code, msg).into()),
        None => Ok(()),
    }
}

/// Writes `value` as pretty JSON to `path`.
pub fn write_json(path: &Path, value: &impl Serialize) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(value).context("serialising the report")?;
    std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(ratio: Option<f64>, shape: Option<f64>) -> DrawRow {
        DrawRow {
            digit: Some(3),
            skill: "digit_3".into(),
            ok: false,
            failures: Vec::new(),
            tracking_rms_m: None,
            tracking_max_m: None,
            drawn_to_mean_rms_m: None,
            path_length_ratio: ratio,
            shape_rms_m: shape,
            mean_to_truth_rms_m: Some(1e-3),
            duration_s: None,
            overruns: None,
            drawn_samples: 0,
            telemetry_missed: 0,
            offset_m: [0.0; 3],
            pen_turn_rad: None,
            reproduction_error_m: 0.0,
            log_likelihood_per_sample: 0.0,
            telemetry_hash: None,
        }
    }

    #[test]
    fn a_mean_that_lost_size_or_shape_fails_and_one_that_kept_them_passes() {
        let mut r = row(Some(0.97), Some(1.2e-3));
        r.judge(false);
        assert!(r.ok, "{:?}", r.failures);
        let mut r = row(Some(0.87), Some(1.2e-3));
        r.judge(false);
        assert!(!r.ok && r.failures[0].contains("path-length ratio 0.870"));
        let mut r = row(Some(0.97), Some(3.6e-3));
        r.judge(false);
        assert!(!r.ok && r.failures[0].contains("shape RMS 3.60 mm"));
        let mut r = row(Some(f64::NAN), Some(1e-3));
        r.judge(false);
        assert!(!r.ok, "a ratio that could not be measured must not pass");
        // Without ground truth (LASA) there is nothing to judge the shape against.
        let mut r = row(None, None);
        r.judge(false);
        assert!(r.ok);
    }

    #[test]
    fn sweep_ranges_parse_and_reject() {
        assert_eq!(parse_sweep("4:10:3").unwrap(), vec![4, 7, 10]);
        assert_eq!(parse_sweep("5:6").unwrap(), vec![5, 6]);
        assert!(parse_sweep("0:5").is_err());
        assert!(parse_sweep("9:5").is_err());
        assert!(parse_sweep("4:x").is_err());
        assert!(parse_sweep("4:100").is_err());
    }
}
