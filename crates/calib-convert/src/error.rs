//! The one error type of calib-convert.

/// Why a message could not be converted. Variants carry the numbers needed to see the problem.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A required PointCloud2 field is absent.
    #[error("point cloud has no field {name:?} (fields: {available:?})")]
    MissingField {
        /// The field.
        name: String,
        /// The fields present.
        available: Vec<String>,
    },
    /// A PointField datatype outside 1..=8.
    #[error("point field {name:?} has unknown datatype {datatype}")]
    BadDatatype {
        /// The field.
        name: String,
        /// The datatype code.
        datatype: u8,
    },
    /// A field that does not fit inside one point.
    #[error("point field {name:?} (offset {offset}, {size} bytes) does not fit in point_step {point_step}")]
    FieldOutsidePoint {
        /// The field.
        name: String,
        /// Its offset.
        offset: u32,
        /// Its size in bytes (element size times count).
        size: usize,
        /// Bytes per point.
        point_step: u32,
    },
    /// point_step 0 with points present.
    #[error("point_step is 0 for a cloud of {width}x{height} points")]
    ZeroPointStep {
        /// Points per row.
        width: u32,
        /// Rows.
        height: u32,
    },
    /// row_step smaller than width * point_step.
    #[error("row_step {row_step} < width {width} * point_step {point_step}")]
    RowStepTooSmall {
        /// Bytes per row.
        row_step: u32,
        /// Points per row.
        width: u32,
        /// Bytes per point.
        point_step: u32,
    },
    /// Payload shorter than the header says.
    #[error("{what}: data has {got} bytes, header needs {expected} ({detail})")]
    DataTooShort {
        /// Message kind.
        what: &'static str,
        /// Bytes required.
        expected: usize,
        /// Bytes present.
        got: usize,
        /// The header fields the requirement comes from.
        detail: String,
    },
    /// Image step smaller than a row of pixels.
    #[error("image step {step} < width {width} * {bytes_per_pixel} bytes per pixel ({encoding})")]
    StepTooSmall {
        /// Bytes per row.
        step: u32,
        /// Pixels per row.
        width: u32,
        /// Bytes per pixel of the encoding.
        bytes_per_pixel: usize,
        /// The encoding.
        encoding: String,
    },
    /// An image encoding this crate does not convert.
    #[error("unsupported image encoding {0:?} (supported: mono8, 8UC1, mono16, 16UC1, rgb8, bgr8, rgba8, bgra8)")]
    UnsupportedEncoding(String),
    /// A compressed image that does not decode.
    #[error("compressed image ({format:?}, {bytes} bytes) does not decode: {source}")]
    Decode {
        /// The message's format string.
        format: String,
        /// Payload size.
        bytes: usize,
        /// The decoder's error.
        #[source]
        source: ::image::ImageError,
    },
    /// A NaN or infinite value.
    #[error("{field} is not finite ({value})")]
    NonFinite {
        /// Which value.
        field: &'static str,
        /// The value.
        value: f64,
    },
    /// A vector that cannot be exactly zero for a working sensor.
    #[error("{field} is exactly zero in all three axes (sensor not publishing real data?)")]
    ZeroVector {
        /// Which vector.
        field: &'static str,
    },
    /// A quaternion that cannot be normalised.
    #[error("quaternion ({x}, {y}, {z}, {w}) has norm {norm}, cannot be normalised")]
    BadQuaternion {
        /// x.
        x: f64,
        /// y.
        y: f64,
        /// z.
        z: f64,
        /// w.
        w: f64,
        /// Its norm.
        norm: f64,
    },
}
