//! `sensor_msgs/Imu` and `MagneticField` to nalgebra vectors (REP-145 conventions).
use calib_msgs::geometry_msgs::Vector3 as RosVector3;
use calib_msgs::sensor_msgs::{Imu, MagneticField};
use nalgebra::{Matrix3, Vector3};

use crate::Error;

/// One IMU reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Header stamp, s.
    pub stamp_s: f64,
    /// Angular velocity, rad/s, IMU frame.
    pub gyro: Vector3<f64>,
    /// Specific force, m/s^2, IMU frame (+g up at rest).
    pub accel: Vector3<f64>,
}

/// What a REP-145 covariance field says.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Covariance {
    /// All zeros: unknown.
    Unknown,
    /// -1 in element 0: the quantity is not estimated.
    NotProvided,
    /// A covariance matrix (row-major in the message).
    Known(Matrix3<f64>),
}

/// Interpret a 3x3 row-major covariance field.
pub fn covariance(c: &[f64; 9]) -> Covariance {
    if c[0] == -1.0 {
        Covariance::NotProvided
    } else if c.iter().all(|v| *v == 0.0) {
        Covariance::Unknown
    } else {
        Covariance::Known(Matrix3::from_row_slice(c))
    }
}

fn finite(v: &RosVector3, field: &'static str) -> Result<Vector3<f64>, Error> {
    for c in [v.x, v.y, v.z] {
        if !c.is_finite() {
            return Err(Error::NonFinite { field, value: c });
        }
    }
    Ok(Vector3::new(v.x, v.y, v.z))
}

/// Gyro and accelerometer of an Imu message. Refuses non-finite values, and an accelerometer
/// reading of exactly (0, 0, 0): a working accelerometer always measures gravity or motion, so
/// an exact zero means a driver that publishes placeholders.
pub fn imu_sample(m: &Imu) -> Result<ImuSample, Error> {
    let gyro = finite(&m.angular_velocity, "angular_velocity")?;
    let accel = finite(&m.linear_acceleration, "linear_acceleration")?;
    if accel == Vector3::zeros() {
        return Err(Error::ZeroVector { field: "linear_acceleration" });
    }
    Ok(ImuSample { stamp_s: m.header.stamp.as_secs_f64(), gyro, accel })
}

/// The field of a MagneticField message, tesla. Refuses non-finite and exactly zero fields.
pub fn magnetic_field(m: &MagneticField) -> Result<Vector3<f64>, Error> {
    let v = finite(&m.magnetic_field, "magnetic_field")?;
    if v == Vector3::zeros() {
        return Err(Error::ZeroVector { field: "magnetic_field" });
    }
    Ok(v)
}

/// nalgebra vector to a ROS Vector3.
pub fn to_ros(v: &Vector3<f64>) -> RosVector3 {
    RosVector3 { x: v.x, y: v.y, z: v.z }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checks() {
        let mut m = Imu::default();
        m.linear_acceleration.z = 9.81;
        m.angular_velocity.x = 0.01;
        let s = imu_sample(&m).unwrap();
        assert_eq!(s.accel, Vector3::new(0.0, 0.0, 9.81));
        m.angular_velocity.y = f64::NAN;
        assert!(matches!(imu_sample(&m), Err(Error::NonFinite { field: "angular_velocity", .. })));
        let z = Imu::default();
        assert!(matches!(imu_sample(&z), Err(Error::ZeroVector { .. })));
        let mut mag = MagneticField::default();
        assert!(magnetic_field(&mag).is_err());
        mag.magnetic_field.x = 2e-5;
        assert_eq!(magnetic_field(&mag).unwrap().x, 2e-5);
        mag.magnetic_field.z = f64::INFINITY;
        assert!(matches!(magnetic_field(&mag), Err(Error::NonFinite { .. })));
    }

    #[test]
    fn covariance_conventions() {
        assert_eq!(covariance(&[0.0; 9]), Covariance::Unknown);
        let mut c = [0.0; 9];
        c[0] = -1.0;
        assert_eq!(covariance(&c), Covariance::NotProvided);
        c[0] = 1.0;
        c[1] = 2.0;
        let Covariance::Known(m) = covariance(&c) else { panic!("known") };
        assert_eq!(m[(0, 1)], 2.0);
    }
}
