//! `sensor_msgs/PointCloud2` decoding for any field layout, datatype and byte order.
//!
//! `x`, `y`, `z` are required; `intensity` (or `reflectivity`), `ring` (or `channel`) and a
//! per-point time (`time`, `t`, `timestamp`, `offset_time`, `time_offset`) are returned when
//! present. Per-point time is in seconds: float fields are taken as seconds, integer fields as
//! nanoseconds (Ouster `t`, Livox `offset_time`), as those drivers publish them.
use calib_msgs::sensor_msgs::{PointCloud2, PointField};
use nalgebra::Point3;

use crate::Error;

/// What to do with points whose x, y or z is NaN or infinite.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NanPolicy {
    /// Drop them (counted in [`Cloud::dropped_non_finite`]). Organised clouds lose their grid.
    #[default]
    Drop,
    /// Keep them (organised clouds keep `width * height` points).
    Keep,
}

/// Decoding options.
#[derive(Debug, Clone, Copy, Default)]
pub struct DecodeOptions {
    /// Non-finite points.
    pub nan: NanPolicy,
}

/// A decoded cloud, in the sensor frame of the message header, metres.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Cloud {
    /// Points.
    pub xyz: Vec<Point3<f64>>,
    /// Intensity per point, when the cloud has an intensity (or reflectivity) field.
    pub intensity: Option<Vec<f32>>,
    /// Laser ring per point, when present.
    pub ring: Option<Vec<u16>>,
    /// Per-point time, seconds (relative or absolute, as the driver publishes it).
    pub time: Option<Vec<f64>>,
    /// Points dropped because x, y or z was not finite.
    pub dropped_non_finite: usize,
    /// `width`, `height` of the message.
    pub width: u32,
    /// Rows of the message.
    pub height: u32,
}

#[derive(Debug, Clone, Copy)]
struct FieldReader {
    offset: usize,
    datatype: u8,
}

impl FieldReader {
    fn read(&self, p: &[u8], big_endian: bool) -> f64 {
        // The layout was validated against point_step: the slice is in bounds.
        let b = &p[self.offset..];
        macro_rules! num {
            ($t:ty, $n:literal) => {{
                let mut a = [0u8; $n];
                a.copy_from_slice(&b[..$n]);
                (if big_endian { <$t>::from_be_bytes(a) } else { <$t>::from_le_bytes(a) }) as f64
            }};
        }
        match self.datatype {
            PointField::INT8 => b[0] as i8 as f64,
            PointField::UINT8 => b[0] as f64,
            PointField::INT16 => num!(i16, 2),
            PointField::UINT16 => num!(u16, 2),
            PointField::INT32 => num!(i32, 4),
            PointField::UINT32 => num!(u32, 4),
            PointField::FLOAT32 => num!(f32, 4),
            _ => num!(f64, 8),
        }
    }
    fn is_integer(&self) -> bool {
        self.datatype != PointField::FLOAT32 && self.datatype != PointField::FLOAT64
    }
}

fn find(fields: &[PointField], names: &[&str], point_step: u32) -> Result<Option<FieldReader>, Error> {
    let Some(f) = fields.iter().find(|f| names.contains(&f.name.as_str())) else { return Ok(None) };
    let size = PointField::datatype_size(f.datatype)
        .ok_or_else(|| Error::BadDatatype { name: f.name.clone(), datatype: f.datatype })?;
    let total = size * f.count.max(1) as usize;
    if f.offset as usize + total > point_step as usize {
        return Err(Error::FieldOutsidePoint { name: f.name.clone(), offset: f.offset, size: total, point_step });
    }
    Ok(Some(FieldReader { offset: f.offset as usize, datatype: f.datatype }))
}

/// Check the layout of a cloud without decoding it: x/y/z present, fields inside a point,
/// `row_step >= width * point_step`, `data.len() >= row_step * height`.
pub fn validate<B: AsRef<[u8]>>(msg: &PointCloud2<B>) -> Result<(), Error> {
    layout(msg).map(|_| ())
}

fn layout<B: AsRef<[u8]>>(msg: &PointCloud2<B>) -> Result<[FieldReader; 3], Error> {
    let mut xyz = [FieldReader { offset: 0, datatype: 0 }; 3];
    for (i, n) in ["x", "y", "z"].iter().enumerate() {
        xyz[i] = find(&msg.fields, &[n], msg.point_step)?.ok_or_else(|| Error::MissingField {
            name: n.to_string(),
            available: msg.fields.iter().map(|f| f.name.clone()).collect(),
        })?;
    }
    let n_points = msg.width as usize * msg.height as usize;
    if n_points > 0 && msg.point_step == 0 {
        return Err(Error::ZeroPointStep { width: msg.width, height: msg.height });
    }
    if (msg.row_step as u64) < msg.width as u64 * msg.point_step as u64 {
        return Err(Error::RowStepTooSmall { row_step: msg.row_step, width: msg.width, point_step: msg.point_step });
    }
    let expected = msg.row_step as usize * msg.height as usize;
    let got = msg.data.as_ref().len();
    if got < expected {
        return Err(Error::DataTooShort {
            what: "PointCloud2",
            expected,
            got,
            detail: format!("row_step {} * height {}", msg.row_step, msg.height),
        });
    }
    Ok(xyz)
}

/// Decode a cloud. See the module docs for the optional fields.
pub fn decode<B: AsRef<[u8]>>(msg: &PointCloud2<B>, options: DecodeOptions) -> Result<Cloud, Error> {
    let xyz_r = layout(msg)?;
    let step = msg.point_step;
    let intensity_r = find(&msg.fields, &["intensity", "reflectivity"], step)?;
    let ring_r = find(&msg.fields, &["ring", "channel"], step)?;
    let time_r = find(&msg.fields, &["time", "t", "timestamp", "offset_time", "time_offset"], step)?;
    let be = msg.is_bigendian;
    let data = msg.data.as_ref();
    let n = msg.width as usize * msg.height as usize;
    let mut out = Cloud {
        xyz: Vec::with_capacity(n),
        intensity: intensity_r.map(|_| Vec::with_capacity(n)),
        ring: ring_r.map(|_| Vec::with_capacity(n)),
        time: time_r.map(|_| Vec::with_capacity(n)),
        dropped_non_finite: 0,
        width: msg.width,
        height: msg.height,
    };
    for row in 0..msg.height as usize {
        let row_data = &data[row * msg.row_step as usize..];
        for col in 0..msg.width as usize {
            let p = &row_data[col * step as usize..(col + 1) * step as usize];
            let v = [xyz_r[0].read(p, be), xyz_r[1].read(p, be), xyz_r[2].read(p, be)];
            if !v.iter().all(|c| c.is_finite()) && options.nan == NanPolicy::Drop {
                out.dropped_non_finite += 1;
                continue;
            }
            out.xyz.push(Point3::new(v[0], v[1], v[2]));
            if let (Some(r), Some(o)) = (intensity_r, out.intensity.as_mut()) {
                o.push(r.read(p, be) as f32);
            }
            if let (Some(r), Some(o)) = (ring_r, out.ring.as_mut()) {
                o.push(r.read(p, be).clamp(0.0, u16::MAX as f64) as u16);
            }
            if let (Some(r), Some(o)) = (time_r, out.time.as_mut()) {
                let t = r.read(p, be);
                o.push(if r.is_integer() { t * 1e-9 } else { t });
            }
        }
    }
    Ok(out)
}

/// Build an unorganised float32 `x y z intensity` cloud (16 bytes per point, little endian);
/// for tests, synthetic data and outputs.
pub fn encode_xyzi(points: &[Point3<f64>], intensity: Option<&[f32]>) -> PointCloud2 {
    let fields = ["x", "y", "z", "intensity"]
        .iter()
        .enumerate()
        .map(|(i, n)| PointField { name: n.to_string(), offset: 4 * i as u32, datatype: PointField::FLOAT32, count: 1 })
        .collect();
    let mut data = Vec::with_capacity(points.len() * 16);
    for (i, p) in points.iter().enumerate() {
        for c in [p.x as f32, p.y as f32, p.z as f32, intensity.and_then(|v| v.get(i)).copied().unwrap_or(0.0)] {
            data.extend_from_slice(&c.to_le_bytes());
        }
    }
    PointCloud2 {
        header: Default::default(),
        height: 1,
        width: points.len() as u32,
        fields,
        is_bigendian: false,
        point_step: 16,
        row_step: 16 * points.len() as u32,
        data,
        is_dense: points.iter().all(|p| p.coords.iter().all(|c| c.is_finite())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field(name: &str, offset: u32, datatype: u8) -> PointField {
        PointField { name: name.into(), offset, datatype, count: 1 }
    }

    #[test]
    fn round_trip_xyzi() {
        let pts = vec![Point3::new(1.0, -2.0, 3.5), Point3::new(0.25, 0.5, -0.75)];
        let msg = encode_xyzi(&pts, Some(&[7.0, 9.0]));
        let c = decode(&msg, DecodeOptions::default()).unwrap();
        assert_eq!(c.xyz, pts); // values exactly representable in f32
        assert_eq!(c.intensity, Some(vec![7.0, 9.0]));
        assert!(c.ring.is_none() && c.time.is_none());
    }

    #[test]
    fn big_endian_mixed_types_and_padding() {
        // x,y,z float64 BE, ring uint16, t uint32 ns, 4 padding bytes, row padding 8 bytes.
        let fields = vec![
            field("x", 0, PointField::FLOAT64),
            field("y", 8, PointField::FLOAT64),
            field("z", 16, PointField::FLOAT64),
            field("ring", 24, PointField::UINT16),
            field("t", 26, PointField::UINT32),
        ];
        let point_step = 34;
        let width = 2;
        let row_step = width * point_step + 8;
        let mut data = Vec::new();
        for row in 0..2u32 {
            for col in 0..width {
                let k = (row * width + col) as f64;
                for c in [k, -k, 0.5 * k] {
                    data.extend_from_slice(&c.to_be_bytes());
                }
                data.extend_from_slice(&(row as u16 + 3).to_be_bytes());
                data.extend_from_slice(&(1000u32 * (col + 1)).to_be_bytes());
                data.extend_from_slice(&[0u8; 4]); // point padding
            }
            data.extend_from_slice(&[0u8; 8]);
        }
        let msg = PointCloud2 {
            header: Default::default(),
            height: 2,
            width,
            fields,
            is_bigendian: true,
            point_step,
            row_step,
            data,
            is_dense: true,
        };
        let c = decode(&msg, DecodeOptions::default()).unwrap();
        assert_eq!(c.xyz.len(), 4);
        assert_eq!(c.xyz[3], Point3::new(3.0, -3.0, 1.5));
        assert_eq!(c.ring, Some(vec![3, 3, 4, 4]));
        let t = c.time.unwrap();
        assert!((t[1] - 2e-6).abs() < 1e-15, "integer time is ns: {}", t[1]);
    }

    #[test]
    fn int16_coordinates_and_nan_policy() {
        let fields = vec![
            field("x", 0, PointField::INT16),
            field("y", 2, PointField::INT16),
            field("z", 4, PointField::FLOAT32),
        ];
        let mut data = Vec::new();
        for (x, z) in [(-5i16, 1.0f32), (7, f32::NAN)] {
            data.extend_from_slice(&x.to_le_bytes());
            data.extend_from_slice(&2i16.to_le_bytes());
            data.extend_from_slice(&z.to_le_bytes());
        }
        let msg = PointCloud2 { height: 1, width: 2, fields, point_step: 8, row_step: 16, data, ..Default::default() };
        let c = decode(&msg, DecodeOptions::default()).unwrap();
        assert_eq!(c.xyz, vec![Point3::new(-5.0, 2.0, 1.0)]);
        assert_eq!(c.dropped_non_finite, 1);
        let k = decode(&msg, DecodeOptions { nan: NanPolicy::Keep }).unwrap();
        assert_eq!(k.xyz.len(), 2);
        assert!(k.xyz[1].z.is_nan());
    }

    #[test]
    fn errors_name_the_problem() {
        let good = encode_xyzi(&[Point3::new(1.0, 2.0, 3.0); 4], None);
        let mut m = good.clone();
        m.fields.retain(|f| f.name != "y");
        assert!(matches!(decode(&m, DecodeOptions::default()), Err(Error::MissingField { name, .. }) if name == "y"));
        let mut m = good.clone();
        m.point_step = 8; // z at offset 8 needs 12 bytes
        assert!(
            matches!(decode(&m, DecodeOptions::default()), Err(Error::FieldOutsidePoint { name, .. }) if name == "z")
        );
        let mut m = good.clone();
        m.row_step = 32;
        assert!(matches!(decode(&m, DecodeOptions::default()), Err(Error::RowStepTooSmall { .. })));
        let mut m = good.clone();
        m.data.truncate(60);
        let e = decode(&m, DecodeOptions::default()).unwrap_err();
        assert!(matches!(e, Error::DataTooShort { expected: 64, got: 60, .. }), "{e}");
        let mut m = good;
        m.fields[0].datatype = 9;
        assert!(matches!(decode(&m, DecodeOptions::default()), Err(Error::BadDatatype { datatype: 9, .. })));
    }
}
