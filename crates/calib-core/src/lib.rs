//! Shared math of arbicalib. The ONLY home of geometry helpers.
//!
//! Conventions (used by every crate of the workspace):
//! - Transforms are named `a_from_b`: they map a point expressed in frame `b` into frame `a`
//!   (`p_a = a_from_b * p_b`). On `/tf_static` that is parent `a`, child `b`.
//! - Camera optical frame: x right, y down, z forward. Body / vehicle frames per REP-103:
//!   x forward, y left, z up. SI units everywhere: m, rad, s, m/s^2, tesla.
//! - All geometry is `f64`.
//!
//! Modules: [`so3`] and [`se3`] (Lie-group helpers on nalgebra types; SE(3) tangents are
//! `[rho; phi]`, translation first), [`robust`] (Huber / Cauchy / Tukey for IRLS), [`lm`] (dense
//! Levenberg-Marquardt on manifolds), [`stats`], [`geodesic`] (icosphere coverage masks),
//! `testing` (feature `testing`: numeric-Jacobian checker), [`hash`] (a fast hasher for integer
//! grid keys), [`geometry`] (Kabsch alignment, algebraic sphere fit), [`kdtree`] (a static 3-D
//! kd-tree), and `camera`.
#![deny(missing_docs)]

pub mod camera;
mod error;
pub mod geodesic;
pub mod geometry;
pub mod hash;
pub mod kdtree;
pub mod lm;
pub mod robust;
pub mod se3;
pub mod so3;
pub mod stats;
#[cfg(any(test, feature = "testing"))]
pub mod testing;

pub use error::Error;
