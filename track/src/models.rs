//! The two MediaPipe Hands models (model complexity 1), converted to ONNX by `./x models` and
//! run with tract.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use tract_onnx::prelude::*;

use crate::TrackError;

/// File name of the palm detector in the models folder.
pub const PALM_MODEL: &str = "palm_detection_full.onnx";
/// File name of the landmark model in the models folder.
pub const LANDMARK_MODEL: &str = "hand_landmark_full.onnx";

/// The models folder of this checkout (git-ignored `models/`, filled by `./x models`).
pub fn default_dir() -> PathBuf {
    PathBuf::from(env!("MIMIC_HAND_MODELS_DIR"))
}

type Plan = Arc<TypedRunnableModel>;

/// One loaded model: its optimised plan and input shape (NHWC).
pub struct Model {
    plan: Plan,
    name: &'static str,
    side: usize,
}

impl Model {
    fn load(dir: &Path, name: &'static str, side: usize) -> Result<Model, TrackError> {
        let path = dir.join(name);
        let fail = |reason: String| TrackError::Model {
            path: path.clone(),
            reason,
        };
        if !path.is_file() {
            return Err(fail("model file not found".into()));
        }
        let plan = tract_onnx::onnx()
            .model_for_path(&path)
            .and_then(|m| m.into_optimized())
            .and_then(|m| m.into_runnable())
            .map_err(|e| fail(format!("cannot be loaded as an ONNX model: {e}")))?;
        let model = Model { plan, name, side };
        // A wrong or truncated file that still parses must not reach the tracker.
        model
            .run(&vec![0.0; side * side * 3])
            .map_err(|e| fail(format!("does not run: {e}")))?;
        Ok(model)
    }

    /// Runs the model on one NHWC image (`side × side × 3`, values in [0, 1]); returns the
    /// flattened outputs in order.
    pub fn run(&self, input: &[f32]) -> Result<Vec<Vec<f32>>, TrackError> {
        let fail = |e: TractError| TrackError::Inference {
            model: self.name,
            reason: e.to_string(),
        };
        let tensor = Tensor::from_shape(&[1, self.side, self.side, 3], input).map_err(fail)?;
        let outputs = self.plan.run(tvec!(tensor.into())).map_err(fail)?;
        outputs
            .iter()
            .map(|t| {
                t.to_plain_array_view::<f32>()
                    .map(|a| a.iter().copied().collect())
                    .map_err(fail)
            })
            .collect()
    }
}

/// The palm detector and the landmark model.
pub struct HandModels {
    /// palm_detection_full: 192×192 input, 2016 boxes × 18 values and 2016 scores.
    pub palm: Model,
    /// hand_landmark_full: 224×224 input, 21×3 crop pixels, presence, handedness, 21×3 world.
    pub landmark: Model,
}

impl HandModels {
    /// Loads both models from `dir` (see [`default_dir`]); an error names the missing or broken
    /// file and the command that provisions it.
    pub fn load(dir: &Path) -> Result<HandModels, TrackError> {
        Ok(HandModels {
            palm: Model::load(dir, PALM_MODEL, crate::anchors::PALM_INPUT)?,
            landmark: Model::load(dir, LANDMARK_MODEL, crate::landmark::LANDMARK_INPUT)?,
        })
    }
}
