//! Helpers shared by the integration tests: the crate's `testing` module.
#![allow(unused_imports)]

pub use calib_multilidar::testing::{err, observations, rot_err_vec_deg, s2s_err};
