//! An experiment's skill: learned through `pipeline::learn_skill` with the library's defaults
//! (exactly what `mimic learn` does with the same inputs and flags), saved as a skill file, and
//! its mean evaluated for reports and figures.

use std::path::{Path, PathBuf};

use anyhow::Context;
use mimic_learn::pipeline::{self, Input, LearnConfig, Learned};
use mimic_promp::skill::SkillFile;
use mimic_promp::{FitOptions, ProMp};
use nalgebra::UnitQuaternion;

/// A learned skill and the file it was saved to.
pub struct LearnedSkill {
    /// Prepared demonstrations, ProMP, metrics and skill file.
    pub learned: Learned,
    /// Skill file path.
    pub path: PathBuf,
}

impl LearnedSkill {
    /// Writes the skill file of `learned` to `path` and keeps both together.
    pub fn save(learned: Learned, path: PathBuf) -> anyhow::Result<LearnedSkill> {
        learned
            .skill
            .save(&path)
            .with_context(|| format!("saving {}", path.display()))?;
        Ok(LearnedSkill { learned, path })
    }

    /// The skill's name (as stored in its file and on the daemon).
    pub fn name(&self) -> &str {
        &self.learned.skill.name
    }
}

/// A skill file like `skill` (name, duration, placement, provenance) for another ProMP `promp`
/// relative to the reference orientation `q_ref`, validated.
pub fn rebuilt(
    skill: &SkillFile,
    promp: &ProMp,
    q_ref: &UnitQuaternion<f64>,
) -> anyhow::Result<SkillFile> {
    let out = SkillFile::from_promp(
        &skill.name,
        promp,
        skill.duration_s,
        q_ref,
        skill.placement.clone(),
        skill.provenance.clone(),
    );
    out.validate()
        .with_context(|| format!("the rebuilt skill {}", skill.name))?;
    Ok(out)
}

/// The learning configuration of `mimic learn --basis N` with no other flag: the library's
/// defaults, whose per-format choices (smoothing and trimming for recordings, none for CSV
/// inputs) apply by themselves. For the synthetic recordings these defaults fit: their longest
/// gap (a 5-frame occlusion, 0.2 s) is within the default `max_gap_s`.
pub fn learn_config(n_basis: usize) -> LearnConfig {
    LearnConfig {
        fit: FitOptions {
            n_basis,
            ..FitOptions::default()
        },
        ..LearnConfig::default()
    }
}

/// Learns `name` from `inputs` with `config` (the one learning path) and saves it to `path`.
pub fn learn(
    name: &str,
    inputs: &[Input],
    config: &LearnConfig,
    path: PathBuf,
) -> anyhow::Result<LearnedSkill> {
    let learned =
        pipeline::learn_skill(name, inputs, config).with_context(|| format!("learning {name}"))?;
    LearnedSkill::save(learned, path)
}

/// Recording folders as pipeline inputs, in the given order and with the paths as given (the
/// skill file's provenance records them so).
pub fn recording_inputs(dirs: &[PathBuf]) -> Vec<Input> {
    dirs.iter().cloned().map(Input::Recording).collect()
}

/// `dir/name.json`: where an experiment keeps a skill file.
pub fn skill_path(dir: &Path, name: &str) -> PathBuf {
    dir.join(format!("{name}.json"))
}

/// `n` evenly spaced phases on [0, 1].
pub fn phases(n: usize) -> Vec<f64> {
    (0..n).map(|i| i as f64 / (n.max(2) - 1) as f64).collect()
}

/// The mean positions (x, y, z) of `p` at `n` evenly spaced phases, shifted by `offset`.
pub fn mean_positions(p: &ProMp, n: usize, offset: [f64; 3]) -> Vec<[f64; 3]> {
    let m = p.mean_trajectory(&phases(n));
    (0..m.nrows())
        .map(|r| [0, 1, 2].map(|c| m[(r, c)] + offset[c]))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phases_span_zero_to_one_evenly() {
        assert_eq!(phases(5), vec![0.0, 0.25, 0.5, 0.75, 1.0]);
        assert_eq!(phases(1), vec![0.0]);
    }
}
