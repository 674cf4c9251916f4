//! The palm detector's 2016 SSD anchors (MediaPipe `SsdAnchorsCalculator`, palm_detection_full).

/// One anchor: a centre in normalised input coordinates (fixed size 1 × 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Anchor {
    /// Centre x in [0, 1].
    pub x: f32,
    /// Centre y in [0, 1].
    pub y: f32,
}

/// Input side of the palm detector (pixels).
pub const PALM_INPUT: usize = 192;
/// Strides of the detector's four output layers; layers of equal stride share one grid.
const STRIDES: [usize; 4] = [8, 16, 16, 16];
/// Anchors per layer and grid cell: one aspect ratio (1.0) plus the interpolated scale.
const ANCHORS_PER_LAYER: usize = 2;
/// Where in its cell an anchor sits.
const ANCHOR_OFFSET: f32 = 0.5;

/// The anchors in the order of the detector's output rows: per stride group, row by row,
/// column by column, then anchor by anchor.
pub fn palm_anchors() -> Vec<Anchor> {
    let mut anchors = Vec::with_capacity(2016);
    let mut layer = 0;
    while layer < STRIDES.len() {
        let stride = STRIDES[layer];
        let same = STRIDES[layer..]
            .iter()
            .take_while(|&&s| s == stride)
            .count();
        let per_cell = same * ANCHORS_PER_LAYER;
        let side = PALM_INPUT.div_ceil(stride);
        for y in 0..side {
            for x in 0..side {
                let centre = Anchor {
                    x: (x as f32 + ANCHOR_OFFSET) / side as f32,
                    y: (y as f32 + ANCHOR_OFFSET) / side as f32,
                };
                anchors.extend(std::iter::repeat_n(centre, per_cell));
            }
        }
        layer += same;
    }
    anchors
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn there_are_2016_anchors_on_two_grids() {
        let a = palm_anchors();
        assert_eq!(a.len(), 2016);
        // 24×24 cells × 2 at stride 8, then 12×12 cells × 6 at stride 16.
        assert_eq!(
            a[0],
            Anchor {
                x: 0.5 / 24.0,
                y: 0.5 / 24.0
            }
        );
        assert_eq!(
            a[2],
            Anchor {
                x: 1.5 / 24.0,
                y: 0.5 / 24.0
            }
        );
        assert_eq!(
            a[1152],
            Anchor {
                x: 0.5 / 12.0,
                y: 0.5 / 12.0
            }
        );
        assert_eq!(a[1157], a[1152]);
        assert_eq!(
            a[1158],
            Anchor {
                x: 1.5 / 12.0,
                y: 0.5 / 12.0
            }
        );
        assert_eq!(
            a[2015],
            Anchor {
                x: 11.5 / 12.0,
                y: 11.5 / 12.0
            }
        );
    }
}
