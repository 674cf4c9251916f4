//! Shared by the tests: the provisioned models, the bundled photographs, and RGB-D frame
//! folders written from them.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use mimic_learn::camera::DepthImage;
use mimic_track::input::FrameSource;
use mimic_track::models::{default_dir, HandModels};
use mimic_track::recording::{write_recording, Summary, TableSource};
use mimic_track::tracker::TrackerConfig;
use mimic_track::TrackError;

/// The models, loaded once per test binary. `./x test` provisions them first (`./x models`).
pub fn models() -> &'static HandModels {
    static MODELS: OnceLock<HandModels> = OnceLock::new();
    MODELS.get_or_init(|| HandModels::load(&default_dir()).unwrap_or_else(|e| panic!("{e}")))
}

/// A bundled photograph (data/hands/).
pub fn photo(name: &str) -> PathBuf {
    PathBuf::from(concat!(env!("MIMIC_DATA_DIR"), "/hands")).join(name)
}

/// The rig file of a test folder: colour 640×480, depth 320×240 at half the focal length, the
/// depth camera `baseline` metres to the colour camera's right.
pub fn rig_json(baseline: f64) -> String {
    format!(
        r#"{{"format_version": 1, "fps": 30,
 "colour": {{"fx": 600, "fy": 600, "cx": 319.5, "cy": 239.5, "width": 640, "height": 480}},
 "depth": {{"fx": 300, "fy": 300, "cx": 159.5, "cy": 119.5, "width": 320, "height": 240, "depth_scale": 0.001}},
 "colour_to_depth": {{"rotation": [[1,0,0],[0,1,0],[0,0,1]], "translation": [{}, 0, 0]}}}}"#,
        -baseline
    )
}

/// Writes a frame folder at `dir` whose colour frames are copies of `colour` files and whose
/// depth frames show a plane at `depth_mm`.
pub fn frame_folder(dir: &Path, colour: &[PathBuf], depth_mm: u16, baseline: f64) {
    std::fs::create_dir_all(dir.join("colour")).unwrap();
    std::fs::create_dir_all(dir.join("depth")).unwrap();
    std::fs::write(dir.join("rgbd.json"), rig_json(baseline)).unwrap();
    let mut depth = DepthImage::zeros(320, 240);
    depth.data.iter_mut().for_each(|d| *d = depth_mm);
    for (i, c) in colour.iter().enumerate() {
        let ext = c.extension().unwrap().to_str().unwrap();
        std::fs::copy(c, dir.join(format!("colour/{i:06}.{ext}"))).unwrap();
        std::fs::write(dir.join(format!("depth/{i:06}.png")), depth.encode_png()).unwrap();
    }
}

/// Tracks `source` with the default tracker (fused, filtered) into the recording `out`.
pub fn track_with(
    source: &dyn FrameSource,
    table: &TableSource,
    out: &Path,
) -> Result<Summary, TrackError> {
    write_recording(
        source,
        models(),
        TrackerConfig::default(),
        table,
        out,
        &mut |_, _| {},
    )
}

/// [`track_with`] without table points, for a source that must track.
pub fn track(source: &dyn FrameSource, out: &Path) -> Summary {
    track_with(source, &TableSource::None, out).unwrap_or_else(|e| panic!("{e}"))
}
