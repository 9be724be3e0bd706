//! One labelled training image, the unit shared by the labeller (which writes them), the
//! dataset reader, training and evaluation.

/// A grayscale frame with its self-supervised affordance centres.
///
/// Masks and direction fields are not stored here: they are rebuilt from `centres` and a
/// radius whenever they are needed, so there is one source of truth.
#[derive(Clone, Debug, PartialEq)]
pub struct LabelledFrame {
    pub height: usize,
    pub width: usize,
    /// Row-major grayscale pixels, `height * width`.
    pub gray: Vec<u8>,
    /// Region centres in pixels as (row, col), continuous coordinates with pixel (r, c)
    /// covering [r, r+1) x [c, c+1).
    pub centres: Vec<[f32; 2]>,
    /// The play episode this frame came from (train/validation splits are by episode).
    pub episode: usize,
}
