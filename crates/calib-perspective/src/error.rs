//! The crate's error type.
use calib_core::camera::CameraError;

/// Everything that makes an input unusable. Degenerate geometry is not an error: it is
/// reported in [`crate::Report::observability`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// A field buffer has the wrong length.
    #[error("field buffer {what} has {got} entries, expected {expected} (= {width}x{height})")]
    FieldBufferSize {
        /// Which buffer.
        what: &'static str,
        /// Its length.
        got: usize,
        /// Expected length.
        expected: usize,
        /// Field width.
        width: usize,
        /// Field height.
        height: usize,
    },
    /// The field resolution is not the image resolution scaled by one factor.
    #[error(
        "field resolution {field_width}x{field_height} is not image {image_width}x{image_height} scaled by one factor ({sx:.4} horizontally, {sy:.4} vertically)"
    )]
    ResolutionMismatch {
        /// Field width.
        field_width: usize,
        /// Field height.
        field_height: usize,
        /// Image width.
        image_width: u32,
        /// Image height.
        image_height: u32,
        /// Horizontal scale.
        sx: f64,
        /// Vertical scale.
        sy: f64,
    },
    /// Too few usable pixels in a view.
    #[error(
        "view has {valid} usable pixels, need at least {min} ({non_finite} non-finite values, {zero_confidence} with zero confidence)"
    )]
    TooFewPixels {
        /// Usable pixels.
        valid: usize,
        /// Required.
        min: usize,
        /// Pixels with NaN / infinite values.
        non_finite: usize,
        /// Pixels with zero confidence in both fields.
        zero_confidence: usize,
    },
    /// A view's image size differs from the first view's (intrinsics are shared).
    #[error("image size {got_width}x{got_height} differs from the first view's {width}x{height}")]
    ImageSizeChanged {
        /// First view's width.
        width: u32,
        /// First view's height.
        height: u32,
        /// This view's width.
        got_width: u32,
        /// This view's height.
        got_height: u32,
    },
    /// `solve` before any view was accepted.
    #[error("no views: push at least one field observation before solve")]
    NoViews,
    /// A configuration value is out of range.
    #[error("invalid config {field} = {value}: {why}")]
    InvalidConfig {
        /// Config field.
        field: &'static str,
        /// Value.
        value: f64,
        /// Why.
        why: &'static str,
    },
    /// Image buffer size does not match width x height.
    #[error("image buffer has {got} pixels, expected {expected} (= {width}x{height})")]
    ImageSize {
        /// Buffer length.
        got: usize,
        /// Expected.
        expected: usize,
        /// Width.
        width: usize,
        /// Height.
        height: usize,
    },
    /// Classical extraction found too few line segments.
    #[error("found {found} line segments longer than {min_length_px:.1} px, need at least {min}")]
    TooFewSegments {
        /// Segments found.
        found: usize,
        /// Needed.
        min: usize,
        /// Length threshold, pixels.
        min_length_px: f64,
    },
    /// Classical extraction found no vertical vanishing point.
    #[error(
        "no vertical vanishing point: best hypothesis explains {inlier_fraction:.3} of the near-vertical segment length (need {min_fraction:.3}) among {candidates} candidate segments"
    )]
    NoVerticalVanishingPoint {
        /// Best inlier length fraction.
        inlier_fraction: f64,
        /// Needed.
        min_fraction: f64,
        /// Near-vertical segments.
        candidates: usize,
    },
    /// Classical extraction: the chosen vertical direction is implausibly far from image-up.
    #[error(
        "no plausible vertical: the Manhattan axis closest to image-up is {tilt_deg:.1} deg from it (limit {max_deg:.1} deg); give an IMU gravity prior"
    )]
    VerticalTooTilted {
        /// Angle between the chosen up direction and the camera's −y axis, degrees.
        tilt_deg: f64,
        /// Limit, degrees.
        max_deg: f64,
    },
    /// A camera model could not be built.
    #[error("camera model: {0}")]
    Camera(#[from] CameraError),
}
