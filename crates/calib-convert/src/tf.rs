//! `geometry_msgs/Transform` <-> `nalgebra::Isometry3<f64>`. A transform maps points of the
//! child frame into the parent frame (`parent_from_child`), as on `/tf_static`.
use calib_msgs::builtin_interfaces::Time;
use calib_msgs::geometry_msgs::{Quaternion, Transform, TransformStamped, Vector3};
use calib_msgs::std_msgs::Header;
use nalgebra::{Isometry3, Quaternion as NQuaternion, Translation3, UnitQuaternion};

use crate::Error;

/// Quaternions whose norm is further than this from 1 are refused rather than normalised:
/// such a message is corrupt, not merely rounded.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// A ROS quaternion as a unit quaternion (normalised when within
/// [`QUATERNION_NORM_TOLERANCE`] of unit norm).
pub fn unit_quaternion(q: &Quaternion) -> Result<UnitQuaternion<f64>, Error> {
    let n = NQuaternion::new(q.w, q.x, q.y, q.z);
    let norm = n.norm();
    if !norm.is_finite() || (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(Error::BadQuaternion { x: q.x, y: q.y, z: q.z, w: q.w, norm });
    }
    Ok(UnitQuaternion::from_quaternion(n))
}

/// `parent_from_child` of a Transform.
pub fn isometry(t: &Transform) -> Result<Isometry3<f64>, Error> {
    let v = &t.translation;
    for (field, value) in [("translation.x", v.x), ("translation.y", v.y), ("translation.z", v.z)] {
        if !value.is_finite() {
            return Err(Error::NonFinite { field, value });
        }
    }
    Ok(Isometry3::from_parts(Translation3::new(v.x, v.y, v.z), unit_quaternion(&t.rotation)?))
}

/// A Transform from an isometry.
pub fn transform(iso: &Isometry3<f64>) -> Transform {
    let q = iso.rotation.quaternion();
    let t = iso.translation.vector;
    Transform {
        translation: Vector3 { x: t.x, y: t.y, z: t.z },
        rotation: Quaternion { x: q.i, y: q.j, z: q.k, w: q.w },
    }
}

/// A TransformStamped `parent_from_child` for `/tf_static`.
pub fn transform_stamped(
    parent: &str,
    child: &str,
    stamp: Time,
    parent_from_child: &Isometry3<f64>,
) -> TransformStamped {
    TransformStamped {
        header: Header { stamp, frame_id: parent.to_string() },
        child_frame_id: child.to_string(),
        transform: transform(parent_from_child),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3 as V3};

    #[test]
    fn round_trip_and_direction() {
        let iso = Isometry3::from_parts(
            Translation3::new(0.5, -0.25, 1.0),
            UnitQuaternion::from_scaled_axis(V3::new(0.1, -0.2, 0.3)),
        );
        let back = isometry(&transform(&iso)).unwrap();
        assert!((back.to_homogeneous() - iso.to_homogeneous()).abs().max() < 1e-12);
        // parent_from_child maps the child origin to the translation.
        assert!((back * Point3::origin() - Point3::new(0.5, -0.25, 1.0)).norm() < 1e-12);
        let ts = transform_stamped("base_link", "imu", Time::default(), &iso);
        assert_eq!((ts.header.frame_id.as_str(), ts.child_frame_id.as_str()), ("base_link", "imu"));
    }

    #[test]
    fn refuses_bad_quaternions() {
        let mut t = Transform::default();
        t.rotation.w = 0.0;
        assert!(matches!(isometry(&t), Err(Error::BadQuaternion { .. })));
        t.rotation.w = 1.0 + 1e-6; // rounding: normalised
        assert!(isometry(&t).is_ok());
        t.translation.x = f64::NAN;
        assert!(matches!(isometry(&t), Err(Error::NonFinite { .. })));
    }
}
