//! Shared math of arbicalib. The ONLY home of geometry helpers.
//!
//! Conventions (used by every crate of the workspace):
//! - Transforms are named `a_from_b`: they map a point expressed in frame `b` into frame `a`
//!   (`p_a = a_from_b * p_b`). On `/tf_static` that is parent `a`, child `b`.
//! - Camera optical frame: x right, y down, z forward. Body / vehicle frames per REP-103:
//!   x forward, y left, z up. SI units everywhere: m, rad, s, m/s^2, tesla.
//! - All geometry is `f64`.
#![deny(missing_docs)]

pub mod camera;
