//! Frame-to-frame hand tracking as MediaPipe's video mode does it: the ROI comes from the
//! previous frame's landmarks, and the palm detector runs only when there is none (first frame,
//! or the presence score dropped below its threshold, or the tracked hand is not the one asked for).

use std::time::{Duration, Instant};

use crate::image::RgbImage;
use crate::landmark::{landmarks, HandLandmarks, MIN_PRESENCE};
use crate::models::HandModels;
use crate::palm::{PalmDetector, MIN_SCORE};
use crate::roi::{rect_from_landmarks, FROM_LANDMARKS};
use crate::TrackError;
use mimic_learn::hand::Handedness;

/// Which hand to track.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HandChoice {
    /// Only a right hand.
    Right,
    /// Only a left hand.
    Left,
    /// The best-scored hand, whichever it is.
    Auto,
}

impl HandChoice {
    fn accepts(self, hand: Handedness) -> bool {
        match self {
            HandChoice::Auto => true,
            HandChoice::Right => hand == Handedness::Right,
            HandChoice::Left => hand == Handedness::Left,
        }
    }
}

/// Tracker settings (defaults: MediaPipe's).
#[derive(Debug, Clone, Copy)]
pub struct TrackerConfig {
    /// Which hand.
    pub hand: HandChoice,
    /// Minimum palm score.
    pub min_palm_score: f32,
    /// Minimum presence score.
    pub min_presence: f32,
    /// Detect in every frame (still images) instead of tracking.
    pub static_mode: bool,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            hand: HandChoice::Auto,
            min_palm_score: MIN_SCORE,
            min_presence: MIN_PRESENCE,
            static_mode: false,
        }
    }
}

/// Time spent per stage and how often each ran.
#[derive(Debug, Clone, Copy, Default)]
pub struct StageTimes {
    /// Palm detection (letterbox, inference, decoding, NMS).
    pub palm: Duration,
    /// Palm detector runs.
    pub palm_runs: usize,
    /// Landmark model (crop, inference, projection).
    pub landmark: Duration,
    /// Landmark model runs.
    pub landmark_runs: usize,
}

/// The tracking state of one video (the models are shared, immutable).
pub struct Tracker {
    config: TrackerConfig,
    detector: PalmDetector,
    input: Vec<f32>,
    previous: Option<HandLandmarks>,
    /// Where the time went.
    pub times: StageTimes,
}

impl Tracker {
    /// A tracker with no hand yet.
    pub fn new(config: TrackerConfig) -> Tracker {
        let mut detector = PalmDetector::default();
        detector.min_score = config.min_palm_score;
        Tracker {
            config,
            detector,
            input: Vec::new(),
            previous: None,
            times: StageTimes::default(),
        }
    }

    /// The hand in this frame, `None` when there is none (of the chosen kind).
    pub fn update(
        &mut self,
        models: &HandModels,
        image: &RgbImage,
    ) -> Result<Option<HandLandmarks>, TrackError> {
        let (w, h) = (image.width as f32, image.height as f32);
        if let (Some(prev), false) = (self.previous.take(), self.config.static_mode) {
            let normalised = prev.pixels.map(|[u, v]| [u / w, v / h]);
            let roi = rect_from_landmarks(&normalised, w, h).transformed(FROM_LANDMARKS, w, h);
            let found = self.landmarks(models, image, &roi)?;
            if self.acceptable(&found) {
                self.previous = Some(found.clone());
                return Ok(Some(found));
            }
        }
        let start = Instant::now();
        let max_palms = if self.config.hand == HandChoice::Auto {
            1
        } else {
            2
        };
        let palms = self.detector.detect(&models.palm, image, max_palms)?;
        self.times.palm += start.elapsed();
        self.times.palm_runs += 1;
        for palm in palms {
            let found = self.landmarks(models, image, &palm.roi(w, h))?;
            if self.acceptable(&found) {
                self.previous = Some(found.clone());
                return Ok(Some(found));
            }
        }
        Ok(None)
    }

    fn acceptable(&self, found: &HandLandmarks) -> bool {
        found.presence >= self.config.min_presence && self.config.hand.accepts(found.handedness())
    }

    fn landmarks(
        &mut self,
        models: &HandModels,
        image: &RgbImage,
        roi: &crate::roi::Rect,
    ) -> Result<HandLandmarks, TrackError> {
        let start = Instant::now();
        let found = landmarks(&models.landmark, image, roi, &mut self.input);
        self.times.landmark += start.elapsed();
        self.times.landmark_runs += 1;
        found
    }
}
