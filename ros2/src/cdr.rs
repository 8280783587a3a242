//! CDR payloads as rmw_zenoh sends them: the 4-byte encapsulation header, then the
//! message in plain CDR (XCDR1), alignment counted from the byte after the header.
//!
//! The body goes through `cdr-encoding` (serde CDR, RustDDS's codec). Decoding checks
//! a size limit first, then the header, and refuses trailing bytes beyond the 3 that
//! a writer may leave as final alignment padding.

use crate::msg::RosMessage;
use byteorder::{BigEndian, LittleEndian};

/// `CDR_LE`: the representation every little-endian ROS 2 host writes.
pub const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// `CDR_BE`, accepted when reading.
pub const CDR_BE: [u8; 4] = [0x00, 0x00, 0x00, 0x00];

/// Why a ROS payload was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CdrError {
    #[error("{ty}: payload of {len} bytes exceeds the {limit}-byte limit")]
    TooLarge { ty: &'static str, len: usize, limit: usize },
    #[error("{ty}: payload of {len} bytes is shorter than the encapsulation header")]
    TooShort { ty: &'static str, len: usize },
    #[error("{ty}: encapsulation {kind:02x?} is not plain CDR (CDR_LE or CDR_BE)")]
    Encapsulation { ty: &'static str, kind: [u8; 2] },
    #[error("{ty}: malformed CDR body: {reason}")]
    Body { ty: &'static str, reason: String },
    #[error("{ty}: {trailing} trailing bytes after the message")]
    Trailing { ty: &'static str, trailing: usize },
}

impl CdrError {
    /// Short, stable label for counters.
    pub fn reason(&self) -> &'static str {
        match self {
            CdrError::TooLarge { .. } => "too_large",
            CdrError::TooShort { .. } => "too_short",
            CdrError::Encapsulation { .. } => "encapsulation",
            CdrError::Body { .. } => "malformed",
            CdrError::Trailing { .. } => "trailing_bytes",
        }
    }
}

/// Header + little-endian body.
pub fn encode<M: RosMessage>(m: &M) -> Vec<u8> {
    let mut out = CDR_LE.to_vec();
    cdr_encoding::to_writer::<M, LittleEndian, _>(&mut out, m).expect("CDR encoding of a navrl message into a Vec cannot fail");
    out
}

/// Decodes a message, refusing payloads over `limit` bytes before looking inside.
pub fn decode<M: RosMessage>(bytes: &[u8], limit: usize) -> Result<M, CdrError> {
    let ty = M::TYPE;
    if bytes.len() > limit {
        return Err(CdrError::TooLarge { ty, len: bytes.len(), limit });
    }
    if bytes.len() < 4 {
        return Err(CdrError::TooShort { ty, len: bytes.len() });
    }
    let body = &bytes[4..];
    let res = match [bytes[0], bytes[1]] {
        [0x00, 0x01] => cdr_encoding::from_bytes::<M, LittleEndian>(body),
        [0x00, 0x00] => cdr_encoding::from_bytes::<M, BigEndian>(body),
        kind => return Err(CdrError::Encapsulation { ty, kind }),
    };
    let (m, used) = res.map_err(|e| CdrError::Body { ty, reason: e.to_string() })?;
    let trailing = body.len() - used;
    if trailing > 3 {
        return Err(CdrError::Trailing { ty, trailing });
    }
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::*;

    #[test]
    fn twist_bytes_by_hand() {
        let t = Twist { linear: Vector3 { x: 0.5, y: 0.0, z: 0.0 }, angular: Vector3 { x: 0.0, y: 0.0, z: -1.0 } };
        let b = encode(&t);
        assert_eq!(b.len(), 4 + 48);
        assert_eq!(&b[..4], &CDR_LE);
        assert_eq!(&b[4..12], &0.5f64.to_le_bytes());
        assert_eq!(&b[44..52], &(-1.0f64).to_le_bytes());
        assert_eq!(decode::<Twist>(&b, 1024).unwrap(), t);
    }

    #[test]
    fn header_string_and_alignment() {
        // Header: sec, nanosec, then the string length counting the NUL, bytes, NUL;
        // the float32 after it aligns to 4 from the byte after the encapsulation header.
        let s = LaserScan { header: Header { stamp: Time { sec: 1, nanosec: 2 }, frame_id: "laser".into() }, angle_min: -1.0, ranges: vec![1.0, f32::INFINITY, f32::NAN], ..Default::default() };
        let b = encode(&s);
        assert_eq!(&b[4..8], &1i32.to_le_bytes());
        assert_eq!(&b[12..16], &6u32.to_le_bytes());
        assert_eq!(&b[16..22], b"laser\0");
        assert_eq!(&b[24..28], &(-1.0f32).to_le_bytes(), "two bytes of padding after the string");
        let d: LaserScan = decode(&b, 1 << 20).unwrap();
        assert_eq!(d.header, s.header);
        assert!(d.ranges[1].is_infinite() && d.ranges[2].is_nan());
    }

    #[test]
    fn refusals() {
        let b = encode(&Twist::default());
        assert!(matches!(decode::<Twist>(&b, 10), Err(CdrError::TooLarge { .. })));
        assert!(matches!(decode::<Twist>(&b[..3], 1024), Err(CdrError::TooShort { .. })));
        assert!(matches!(decode::<Twist>(&b[..20], 1024), Err(CdrError::Body { .. })));
        let mut pl = b.clone();
        pl[1] = 0x03;
        assert!(matches!(decode::<Twist>(&pl, 1024), Err(CdrError::Encapsulation { .. })));
        let mut long = b.clone();
        long.extend_from_slice(&[0; 8]);
        assert!(matches!(decode::<Twist>(&long, 1024), Err(CdrError::Trailing { trailing: 8, .. })));
        // A sequence claiming 2^32 - 1 elements fails on the data, without allocating it.
        let mut p = encode(&Path::default());
        let n = p.len();
        p[n - 4..].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(matches!(decode::<Path>(&p, 1024), Err(CdrError::Body { .. })));
    }
}
