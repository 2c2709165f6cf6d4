//! OMG CDR (XCDR1, "plain CDR") as ROS 2 uses it, through serde.
//!
//! A serialized ROS message is a 4-byte encapsulation header (`00 01 00 00` little endian,
//! `00 00 00 00` big endian) followed by the body. Alignment of every primitive is its own size
//! (8 for 64-bit values), measured from the start of the body. Strings are a `u32` length that
//! counts the terminating NUL, the bytes, and the NUL; sequences a `u32` element count and the
//! elements; fixed arrays (serde tuples) just the elements.
//!
//! Decoding never trusts a length: every count is checked against the bytes that remain before
//! anything is allocated, so a corrupt or hostile buffer gives a [`CdrError`], never a panic or a
//! huge allocation. `&[u8]` / `&str` fields borrow from the input (no copy of the payload).
use serde::de::{self, DeserializeSeed, IntoDeserializer, SeqAccess, Visitor};
use serde::ser::{self, Serialize};
use std::fmt;

/// Encapsulation header of little-endian plain CDR.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// Encapsulation header of big-endian plain CDR.
pub const CDR_BE_HEADER: [u8; 4] = [0x00, 0x00, 0x00, 0x00];

/// Errors of the CDR codec, with the byte offset (within the body) where they happened.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum CdrError {
    /// The buffer ended before a value.
    #[error("CDR buffer ends at byte {len} but {needed} more bytes are needed at offset {offset}")]
    Truncated {
        /// Offset where the read started.
        offset: usize,
        /// Bytes needed.
        needed: usize,
        /// Length of the body.
        len: usize,
    },
    /// A sequence or string length that cannot fit in what remains.
    #[error("CDR length {count} at offset {offset} runs past the buffer ({remaining} bytes remain)")]
    LengthPastEnd {
        /// Offset of the length field.
        offset: usize,
        /// The length read.
        count: u64,
        /// Bytes remaining after the length field.
        remaining: usize,
    },
    /// Payload shorter than the 4-byte encapsulation header.
    #[error("payload of {0} bytes is shorter than the 4-byte CDR encapsulation header")]
    NoHeader(usize),
    /// Encapsulation other than plain CDR (e.g. XCDR2, PL_CDR).
    #[error("unsupported CDR encapsulation {0:02x}{1:02x} (only plain CDR, 0000 / 0001, is supported)")]
    Encapsulation(u8, u8),
    /// A string that is not NUL terminated or not UTF-8.
    #[error("invalid string at offset {offset}: {reason}")]
    BadString {
        /// Offset of the string's length field.
        offset: usize,
        /// What is wrong.
        reason: &'static str,
    },
    /// A bool that is neither 0 nor 1.
    #[error("invalid bool value {value} at offset {offset}")]
    BadBool {
        /// Offset.
        offset: usize,
        /// Value read.
        value: u8,
    },
    /// Bytes left over after the message (only reported by [`decode_exact`]).
    #[error("{0} bytes left over after the message")]
    TrailingBytes(usize),
    /// A serde type CDR cannot represent (maps, options, untyped values).
    #[error("CDR cannot represent {0}")]
    Unsupported(&'static str),
    /// A sequence longer than u32::MAX elements.
    #[error("sequence of {0} elements is too long for CDR")]
    TooLong(usize),
    /// Error raised by a serde implementation.
    #[error("{0}")]
    Custom(String),
}

impl ser::Error for CdrError {
    fn custom<T: fmt::Display>(msg: T) -> Self {
        CdrError::Custom(msg.to_string())
    }
}
impl de::Error for CdrError {
    fn custom<T: fmt::Display>(msg: T) -> Self {
        CdrError::Custom(msg.to_string())
    }
}

// ------------------------------------------------------------------ encode ----

/// Serialize a message with the little-endian encapsulation header, as rmw hands it to rosbag2.
pub fn encode<T: Serialize + ?Sized>(msg: &T) -> Result<Vec<u8>, CdrError> {
    let mut out = Vec::with_capacity(256);
    encode_into(msg, &mut out)?;
    Ok(out)
}

/// Like [`encode`], appending to `out` (cleared first) so a buffer can be reused.
pub fn encode_into<T: Serialize + ?Sized>(msg: &T, out: &mut Vec<u8>) -> Result<(), CdrError> {
    out.clear();
    out.extend_from_slice(&CDR_LE_HEADER);
    let mut s = Serializer { out, base: 4, big_endian: false };
    msg.serialize(&mut s)
}

/// Serialize a message with the big-endian encapsulation header.
pub fn encode_big_endian<T: Serialize + ?Sized>(msg: &T) -> Result<Vec<u8>, CdrError> {
    let mut out = Vec::with_capacity(256);
    out.extend_from_slice(&CDR_BE_HEADER);
    let mut s = Serializer { out: &mut out, base: 4, big_endian: true };
    msg.serialize(&mut s)?;
    Ok(out)
}

struct Serializer<'a> {
    out: &'a mut Vec<u8>,
    base: usize,
    big_endian: bool,
}

impl Serializer<'_> {
    #[inline]
    fn align(&mut self, n: usize) {
        let pos = self.out.len() - self.base;
        let pad = (n - pos % n) % n;
        self.out.extend(std::iter::repeat_n(0u8, pad));
    }
    #[inline]
    fn put<const N: usize>(&mut self, le: [u8; N], be: [u8; N]) {
        self.align(N);
        self.out.extend_from_slice(if self.big_endian { &be } else { &le });
    }
    fn put_len(&mut self, len: usize) -> Result<(), CdrError> {
        let n = u32::try_from(len).map_err(|_| CdrError::TooLong(len))?;
        self.put(n.to_le_bytes(), n.to_be_bytes());
        Ok(())
    }
}

impl ser::Serializer for &mut Serializer<'_> {
    type Ok = ();
    type Error = CdrError;
    type SerializeSeq = Self;
    type SerializeTuple = Self;
    type SerializeTupleStruct = Self;
    type SerializeTupleVariant = ser::Impossible<(), CdrError>;
    type SerializeMap = ser::Impossible<(), CdrError>;
    type SerializeStruct = Self;
    type SerializeStructVariant = ser::Impossible<(), CdrError>;

    fn serialize_bool(self, v: bool) -> Result<(), CdrError> {
        self.out.push(v as u8);
        Ok(())
    }
    fn serialize_i8(self, v: i8) -> Result<(), CdrError> {
        self.out.push(v as u8);
        Ok(())
    }
    fn serialize_u8(self, v: u8) -> Result<(), CdrError> {
        self.out.push(v);
        Ok(())
    }
    fn serialize_i16(self, v: i16) -> Result<(), CdrError> {
        self.put(v.to_le_bytes(), v.to_be_bytes());
        Ok(())
    }
    fn serialize_u16(self, v: u16) -> Result<(), CdrError> {
        self.put(v.to_le_bytes(), v.to_be_bytes());
        Ok(())
    }
    fn serialize_i32(self, v: i32) -> Result<(), CdrError> {
        self.put(v.to_le_bytes(), v.to_be_bytes());
        Ok(())
    }
    fn serialize_u32(self, v: u32) -> Result<(), CdrError> {
        self.put(v.to_le_bytes(), v.to_be_bytes());
        Ok(())
    }
    fn serialize_i64(self, v: i64) -> Result<(), CdrError> {
        self.put(v.to_le_bytes(), v.to_be_bytes());
        Ok(())
    }
    fn serialize_u64(self, v: u64) -> Result<(), CdrError> {
        self.put(v.to_le_bytes(), v.to_be_bytes());
        Ok(())
    }
    fn serialize_f32(self, v: f32) -> Result<(), CdrError> {
        self.put(v.to_le_bytes(), v.to_be_bytes());
        Ok(())
    }
    fn serialize_f64(self, v: f64) -> Result<(), CdrError> {
        self.put(v.to_le_bytes(), v.to_be_bytes());
        Ok(())
    }
    fn serialize_char(self, v: char) -> Result<(), CdrError> {
        // ROS `char` is uint8; a wider char cannot be represented.
        let b = u8::try_from(u32::from(v)).map_err(|_| CdrError::Unsupported("a char above U+00FF"))?;
        self.out.push(b);
        Ok(())
    }
    fn serialize_str(self, v: &str) -> Result<(), CdrError> {
        self.put_len(v.len() + 1)?;
        self.out.extend_from_slice(v.as_bytes());
        self.out.push(0);
        Ok(())
    }
    fn serialize_bytes(self, v: &[u8]) -> Result<(), CdrError> {
        self.put_len(v.len())?;
        self.out.extend_from_slice(v);
        Ok(())
    }
    fn serialize_none(self) -> Result<(), CdrError> {
        Err(CdrError::Unsupported("an Option"))
    }
    fn serialize_some<T: Serialize + ?Sized>(self, _: &T) -> Result<(), CdrError> {
        Err(CdrError::Unsupported("an Option"))
    }
    fn serialize_unit(self) -> Result<(), CdrError> {
        Ok(())
    }
    fn serialize_unit_struct(self, _: &'static str) -> Result<(), CdrError> {
        Ok(())
    }
    fn serialize_unit_variant(self, _: &'static str, idx: u32, _: &'static str) -> Result<(), CdrError> {
        self.serialize_u32(idx)
    }
    fn serialize_newtype_struct<T: Serialize + ?Sized>(self, _: &'static str, v: &T) -> Result<(), CdrError> {
        v.serialize(self)
    }
    fn serialize_newtype_variant<T: Serialize + ?Sized>(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: &T,
    ) -> Result<(), CdrError> {
        Err(CdrError::Unsupported("an enum with data"))
    }
    fn serialize_seq(self, len: Option<usize>) -> Result<Self, CdrError> {
        let len = len.ok_or(CdrError::Unsupported("a sequence of unknown length"))?;
        self.put_len(len)?;
        Ok(self)
    }
    fn serialize_tuple(self, _: usize) -> Result<Self, CdrError> {
        Ok(self)
    }
    fn serialize_tuple_struct(self, _: &'static str, _: usize) -> Result<Self, CdrError> {
        Ok(self)
    }
    fn serialize_tuple_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeTupleVariant, CdrError> {
        Err(CdrError::Unsupported("an enum with data"))
    }
    fn serialize_map(self, _: Option<usize>) -> Result<Self::SerializeMap, CdrError> {
        Err(CdrError::Unsupported("a map"))
    }
    fn serialize_struct(self, _: &'static str, _: usize) -> Result<Self, CdrError> {
        Ok(self)
    }
    fn serialize_struct_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeStructVariant, CdrError> {
        Err(CdrError::Unsupported("an enum with data"))
    }
}

macro_rules! compound {
    ($tr:ident, $m:ident) => {
        impl ser::$tr for &mut Serializer<'_> {
            type Ok = ();
            type Error = CdrError;
            fn $m<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), CdrError> {
                v.serialize(&mut **self)
            }
            fn end(self) -> Result<(), CdrError> {
                Ok(())
            }
        }
    };
}
compound!(SerializeSeq, serialize_element);
compound!(SerializeTuple, serialize_element);
compound!(SerializeTupleStruct, serialize_field);

impl ser::SerializeStruct for &mut Serializer<'_> {
    type Ok = ();
    type Error = CdrError;
    fn serialize_field<T: Serialize + ?Sized>(&mut self, _: &'static str, v: &T) -> Result<(), CdrError> {
        v.serialize(&mut **self)
    }
    fn end(self) -> Result<(), CdrError> {
        Ok(())
    }
}

// ------------------------------------------------------------------ decode ----

/// Decode a payload that starts with the encapsulation header (little or big endian).
/// Trailing bytes after the message are allowed (rmw pads to 4 bytes).
pub fn decode<'a, T: de::Deserialize<'a>>(payload: &'a [u8]) -> Result<T, CdrError> {
    decode_with_len(payload).map(|(v, _)| v)
}

/// Like [`decode`], but more than 3 bytes of padding after the message are an error.
pub fn decode_exact<'a, T: de::Deserialize<'a>>(payload: &'a [u8]) -> Result<T, CdrError> {
    let (v, used) = decode_with_len(payload)?;
    let left = payload.len() - 4 - used;
    if left > 3 {
        return Err(CdrError::TrailingBytes(left));
    }
    Ok(v)
}

fn decode_with_len<'a, T: de::Deserialize<'a>>(payload: &'a [u8]) -> Result<(T, usize), CdrError> {
    if payload.len() < 4 {
        return Err(CdrError::NoHeader(payload.len()));
    }
    let big_endian = match (payload[0], payload[1]) {
        (0x00, 0x01) => false,
        (0x00, 0x00) => true,
        (a, b) => return Err(CdrError::Encapsulation(a, b)),
    };
    let mut d = Deserializer { buf: &payload[4..], pos: 0, big_endian };
    let v = T::deserialize(&mut d)?;
    Ok((v, d.pos))
}

/// Decode a CDR body (no encapsulation header).
pub fn decode_body<'a, T: de::Deserialize<'a>>(body: &'a [u8], big_endian: bool) -> Result<T, CdrError> {
    let mut d = Deserializer { buf: body, pos: 0, big_endian };
    T::deserialize(&mut d)
}

struct Deserializer<'de> {
    buf: &'de [u8],
    pos: usize,
    big_endian: bool,
}

impl<'de> Deserializer<'de> {
    #[inline]
    fn align(&mut self, n: usize) -> Result<(), CdrError> {
        let pad = (n - self.pos % n) % n;
        if self.pos + pad > self.buf.len() {
            return Err(self.truncated(pad));
        }
        self.pos += pad;
        Ok(())
    }
    fn truncated(&self, needed: usize) -> CdrError {
        CdrError::Truncated { offset: self.pos, needed, len: self.buf.len() }
    }
    #[inline]
    fn take(&mut self, n: usize) -> Result<&'de [u8], CdrError> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.buf.len()).ok_or_else(|| self.truncated(n))?;
        let s = &self.buf[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    #[inline]
    fn fixed<const N: usize>(&mut self) -> Result<[u8; N], CdrError> {
        self.align(N)?;
        let s = self.take(N)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }
    #[inline]
    fn read_u32(&mut self) -> Result<u32, CdrError> {
        let b = self.fixed::<4>()?;
        Ok(if self.big_endian { u32::from_be_bytes(b) } else { u32::from_le_bytes(b) })
    }
    /// A length prefix whose elements occupy at least `min_elem_size` bytes each.
    fn read_len(&mut self, min_elem_size: usize) -> Result<usize, CdrError> {
        let at = self.pos;
        let n = self.read_u32()? as usize;
        let remaining = self.buf.len() - self.pos;
        if n.saturating_mul(min_elem_size) > remaining {
            return Err(CdrError::LengthPastEnd { offset: at, count: n as u64, remaining });
        }
        Ok(n)
    }
    fn read_str(&mut self) -> Result<&'de str, CdrError> {
        let at = self.pos;
        let n = self.read_len(1)?;
        if n == 0 {
            // Some writers send length 0 for an empty string.
            return Ok("");
        }
        let s = self.take(n)?;
        let (last, text) = s.split_last().ok_or(CdrError::BadString { offset: at, reason: "empty" })?;
        if *last != 0 {
            return Err(CdrError::BadString { offset: at, reason: "no terminating NUL" });
        }
        std::str::from_utf8(text).map_err(|_| CdrError::BadString { offset: at, reason: "not UTF-8" })
    }
}

macro_rules! de_num {
    ($m:ident, $visit:ident, $t:ty, $n:literal) => {
        fn $m<V: Visitor<'de>>(self, v: V) -> Result<V::Value, CdrError> {
            let b = self.fixed::<$n>()?;
            v.$visit(if self.big_endian { <$t>::from_be_bytes(b) } else { <$t>::from_le_bytes(b) })
        }
    };
}

impl<'de> de::Deserializer<'de> for &mut Deserializer<'de> {
    type Error = CdrError;

    fn deserialize_any<V: Visitor<'de>>(self, _: V) -> Result<V::Value, CdrError> {
        Err(CdrError::Unsupported("untyped values (CDR is not self-describing)"))
    }
    fn deserialize_bool<V: Visitor<'de>>(self, v: V) -> Result<V::Value, CdrError> {
        let at = self.pos;
        match self.take(1)?[0] {
            0 => v.visit_bool(false),
            1 => v.visit_bool(true),
            value => Err(CdrError::BadBool { offset: at, value }),
        }
    }
    fn deserialize_i8<V: Visitor<'de>>(self, v: V) -> Result<V::Value, CdrError> {
        v.visit_i8(self.take(1)?[0] as i8)
    }
    fn deserialize_u8<V: Visitor<'de>>(self, v: V) -> Result<V::Value, CdrError> {
        v.visit_u8(self.take(1)?[0])
    }
    de_num!(deserialize_i16, visit_i16, i16, 2);
    de_num!(deserialize_u16, visit_u16, u16, 2);
    de_num!(deserialize_i32, visit_i32, i32, 4);
    de_num!(deserialize_u32, visit_u32, u32, 4);
    de_num!(deserialize_i64, visit_i64, i64, 8);
    de_num!(deserialize_u64, visit_u64, u64, 8);
    de_num!(deserialize_f32, visit_f32, f32, 4);
    de_num!(deserialize_f64, visit_f64, f64, 8);
    fn deserialize_char<V: Visitor<'de>>(self, v: V) -> Result<V::Value, CdrError> {
        v.visit_char(char::from(self.take(1)?[0]))
    }
    fn deserialize_str<V: Visitor<'de>>(self, v: V) -> Result<V::Value, CdrError> {
        v.visit_borrowed_str(self.read_str()?)
    }
    fn deserialize_string<V: Visitor<'de>>(self, v: V) -> Result<V::Value, CdrError> {
        v.visit_borrowed_str(self.read_str()?)
    }
    fn deserialize_bytes<V: Visitor<'de>>(self, v: V) -> Result<V::Value, CdrError> {
        let n = self.read_len(1)?;
        v.visit_borrowed_bytes(self.take(n)?)
    }
    fn deserialize_byte_buf<V: Visitor<'de>>(self, v: V) -> Result<V::Value, CdrError> {
        self.deserialize_bytes(v)
    }
    fn deserialize_option<V: Visitor<'de>>(self, _: V) -> Result<V::Value, CdrError> {
        Err(CdrError::Unsupported("an Option"))
    }
    fn deserialize_unit<V: Visitor<'de>>(self, v: V) -> Result<V::Value, CdrError> {
        v.visit_unit()
    }
    fn deserialize_unit_struct<V: Visitor<'de>>(self, _: &'static str, v: V) -> Result<V::Value, CdrError> {
        v.visit_unit()
    }
    fn deserialize_newtype_struct<V: Visitor<'de>>(self, _: &'static str, v: V) -> Result<V::Value, CdrError> {
        v.visit_newtype_struct(self)
    }
    fn deserialize_seq<V: Visitor<'de>>(self, v: V) -> Result<V::Value, CdrError> {
        // Every element of a ROS type occupies at least one byte, so a count larger than the
        // bytes left is corrupt: reject it before the visitor allocates anything.
        let n = self.read_len(1)?;
        v.visit_seq(Elements { de: self, left: n })
    }
    fn deserialize_tuple<V: Visitor<'de>>(self, len: usize, v: V) -> Result<V::Value, CdrError> {
        v.visit_seq(Elements { de: self, left: len })
    }
    fn deserialize_tuple_struct<V: Visitor<'de>>(
        self,
        _: &'static str,
        len: usize,
        v: V,
    ) -> Result<V::Value, CdrError> {
        v.visit_seq(Elements { de: self, left: len })
    }
    fn deserialize_map<V: Visitor<'de>>(self, _: V) -> Result<V::Value, CdrError> {
        Err(CdrError::Unsupported("a map"))
    }
    fn deserialize_struct<V: Visitor<'de>>(
        self,
        _: &'static str,
        fields: &'static [&'static str],
        v: V,
    ) -> Result<V::Value, CdrError> {
        v.visit_seq(Elements { de: self, left: fields.len() })
    }
    fn deserialize_enum<V: Visitor<'de>>(
        self,
        _: &'static str,
        _: &'static [&'static str],
        v: V,
    ) -> Result<V::Value, CdrError> {
        let idx = self.read_u32()?;
        v.visit_enum(idx.into_deserializer())
    }
    fn deserialize_identifier<V: Visitor<'de>>(self, _: V) -> Result<V::Value, CdrError> {
        Err(CdrError::Unsupported("identifiers"))
    }
    fn deserialize_ignored_any<V: Visitor<'de>>(self, _: V) -> Result<V::Value, CdrError> {
        Err(CdrError::Unsupported("ignored values"))
    }
    fn is_human_readable(&self) -> bool {
        false
    }
}

struct Elements<'a, 'de> {
    de: &'a mut Deserializer<'de>,
    left: usize,
}

impl<'de> SeqAccess<'de> for Elements<'_, 'de> {
    type Error = CdrError;
    fn next_element_seed<T: DeserializeSeed<'de>>(&mut self, seed: T) -> Result<Option<T::Value>, CdrError> {
        if self.left == 0 {
            return Ok(None);
        }
        self.left -= 1;
        seed.deserialize(&mut *self.de).map(Some)
    }
    fn size_hint(&self) -> Option<usize> {
        // Never more than the bytes that remain: bounds what a visitor preallocates.
        Some(self.left.min(self.de.buf.len() - self.de.pos))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use calib_msgs::geometry_msgs::{PoseWithCovariance, Vector3};
    use calib_msgs::sensor_msgs::{Imu, PointCloud2, PointField};
    use calib_msgs::std_msgs::Header;

    fn imu() -> Imu {
        Imu {
            header: Header {
                stamp: calib_msgs::builtin_interfaces::Time { sec: 5, nanosec: 7 },
                frame_id: "imu".into(),
            },
            linear_acceleration: Vector3 { x: 0.1, y: -0.2, z: 9.81 },
            orientation_covariance: [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            ..Default::default()
        }
    }

    #[test]
    fn imu_layout_is_ros_layout() {
        let b = encode(&imu()).unwrap();
        // header: sec (4) nanosec (4) strlen (4) "imu\0" (4) = 16 bytes, then orientation
        // aligned to 8 relative to the body start.
        assert_eq!(&b[..4], &CDR_LE_HEADER);
        assert_eq!(&b[4..8], &5i32.to_le_bytes());
        assert_eq!(&b[12..16], &4u32.to_le_bytes());
        assert_eq!(&b[16..20], b"imu\0");
        assert_eq!(b.len(), 4 + 16 + 4 * 8 + 9 * 8 + 3 * 8 + 9 * 8 + 3 * 8 + 9 * 8);
        let back: Imu = decode_exact(&b).unwrap();
        assert_eq!(back, imu());
    }

    #[test]
    fn big_endian_round_trip() {
        let b = encode_big_endian(&imu()).unwrap();
        assert_eq!(&b[..4], &CDR_BE_HEADER);
        assert_eq!(&b[4..8], &5i32.to_be_bytes());
        let back: Imu = decode(&b).unwrap();
        assert_eq!(back, imu());
    }

    #[test]
    fn large_fixed_arrays_round_trip() {
        let mut p = PoseWithCovariance::default();
        for (i, c) in p.covariance.iter_mut().enumerate() {
            *c = i as f64;
        }
        let b = encode(&p).unwrap();
        assert_eq!(b.len(), 4 + 7 * 8 + 36 * 8);
        assert_eq!(decode::<PoseWithCovariance>(&b).unwrap(), p);
    }

    #[test]
    fn borrowed_payload_is_not_copied() {
        let pc = PointCloud2 {
            fields: vec![PointField { name: "x".into(), offset: 0, datatype: PointField::FLOAT32, count: 1 }],
            data: vec![7u8; 1000],
            ..Default::default()
        };
        let b = encode(&pc).unwrap();
        let view: PointCloud2<&[u8]> = decode(&b).unwrap();
        let start = b.as_ptr() as usize;
        let p = view.data.as_ptr() as usize;
        assert!(p >= start && p + 1000 <= start + b.len(), "data must point into the input buffer");
        assert_eq!(view.data, &pc.data[..]);
    }

    #[test]
    fn absurd_lengths_are_errors_without_allocation() {
        let mut b = encode(&imu()).unwrap();
        b[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(matches!(decode::<Imu>(&b), Err(CdrError::LengthPastEnd { .. })));
        let pc = PointCloud2::<Vec<u8>>::default();
        let mut b = encode(&pc).unwrap();
        // encapsulation (4), stamp (8), frame_id "" = len 1 + NUL (5, padded to 8), height,
        // width, then the fields count.
        let off = 4 + 8 + 8 + 4 + 4;
        b[off..off + 4].copy_from_slice(&0x7fff_ffffu32.to_le_bytes());
        assert!(matches!(decode::<PointCloud2>(&b), Err(CdrError::LengthPastEnd { .. })));
    }

    #[test]
    fn every_truncation_is_an_error() {
        let b = encode(&imu()).unwrap();
        for n in 0..b.len() {
            assert!(decode::<Imu>(&b[..n]).is_err(), "prefix of {n} bytes decoded");
        }
    }

    #[test]
    fn bad_header_and_bool() {
        assert_eq!(decode::<Imu>(&[0, 1]), Err(CdrError::NoHeader(2)));
        assert_eq!(decode::<Imu>(&[0, 7, 0, 0]), Err(CdrError::Encapsulation(0, 7)));
        let mut b = encode(&PointCloud2::<Vec<u8>>::default()).unwrap();
        let n = b.len();
        b[n - 1] = 9;
        assert!(matches!(decode::<PointCloud2>(&b), Err(CdrError::BadBool { value: 9, .. })));
    }
}
