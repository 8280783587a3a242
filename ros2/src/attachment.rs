//! The attachment rmw_zenoh puts on every sample (Jazzy 0.2.4 and later, Kilted,
//! Rolling), in zenoh-ext's serialisation: 33 bytes.
//!
//! | bytes | field |
//! |---|---|
//! | 0..8 | sequence number, i64 little-endian (a publisher's first sample is 1) |
//! | 8..16 | source timestamp, i64 little-endian, ns since the Unix epoch |
//! | 16 | 0x10: the GID's length as a LEB128 varint |
//! | 17..33 | the publisher's 16-byte GID |
//!
//! rmw_zenoh drops a sample without one.

/// Length of the attachment.
pub const LEN: usize = 33;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Attachment {
    pub sequence_number: i64,
    pub source_timestamp_ns: i64,
    pub gid: [u8; 16],
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AttachmentError {
    #[error("attachment of {0} bytes, rmw_zenoh's is 33")]
    Length(usize),
    #[error("attachment's GID length byte is {0:#04x}, expected 0x10")]
    GidLength(u8),
}

impl Attachment {
    pub fn encode(&self) -> [u8; LEN] {
        let mut b = [0u8; LEN];
        b[0..8].copy_from_slice(&self.sequence_number.to_le_bytes());
        b[8..16].copy_from_slice(&self.source_timestamp_ns.to_le_bytes());
        b[16] = 16;
        b[17..33].copy_from_slice(&self.gid);
        b
    }

    pub fn decode(b: &[u8]) -> Result<Attachment, AttachmentError> {
        if b.len() != LEN {
            return Err(AttachmentError::Length(b.len()));
        }
        if b[16] != 16 {
            return Err(AttachmentError::GidLength(b[16]));
        }
        let i64_at = |k: usize| i64::from_le_bytes(b[k..k + 8].try_into().expect("8 bytes"));
        Ok(Attachment { sequence_number: i64_at(0), source_timestamp_ns: i64_at(8), gid: b[17..33].try_into().expect("16 bytes") })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_and_round_trip() {
        let a = Attachment { sequence_number: 1, source_timestamp_ns: 0x0102_0304_0506_0708, gid: [7; 16] };
        let b = a.encode();
        assert_eq!(b[0], 1);
        assert_eq!(&b[8..16], &[8, 7, 6, 5, 4, 3, 2, 1]);
        assert_eq!(b[16], 0x10);
        assert_eq!(Attachment::decode(&b), Ok(a));
        assert_eq!(Attachment::decode(&b[..32]), Err(AttachmentError::Length(32)));
        let mut bad = b;
        bad[16] = 3;
        assert_eq!(Attachment::decode(&bad), Err(AttachmentError::GidLength(3)));
    }
}
