//! Float arrays on the wire as a length and raw little-endian bytes: bincode would
//! otherwise encode them one element at a time, which dominates decoding at the
//! replay server's ingest rates.

use bincode::de::{read::Reader, Decoder};
use bincode::enc::{write::Writer, Encoder};
use bincode::error::{DecodeError, EncodeError};
use bincode::{Decode, Encode};

#[derive(Clone, Debug, Default, PartialEq)]
pub struct F32s(pub Vec<f32>);

impl F32s {
    /// Index of the first non-finite value.
    pub fn first_non_finite(&self) -> Option<usize> {
        self.0.iter().position(|v| !v.is_finite())
    }
    pub fn len(&self) -> usize {
        self.0.len()
    }
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

impl From<Vec<f32>> for F32s {
    fn from(v: Vec<f32>) -> Self {
        F32s(v)
    }
}

#[cfg(target_endian = "big")]
compile_error!("navrl's wire format writes floats as native little-endian bytes");

impl Encode for F32s {
    fn encode<E: Encoder>(&self, encoder: &mut E) -> Result<(), EncodeError> {
        (self.0.len() as u64).encode(encoder)?;
        // SAFETY: f32 has no padding; on little-endian targets its bytes are the wire bytes.
        let bytes = unsafe { std::slice::from_raw_parts(self.0.as_ptr() as *const u8, self.0.len() * 4) };
        encoder.writer().write(bytes)
    }
}

impl<C> Decode<C> for F32s {
    fn decode<D: Decoder<Context = C>>(decoder: &mut D) -> Result<Self, DecodeError> {
        let len = u64::decode(decoder)?;
        let len = usize::try_from(len).map_err(|_| DecodeError::Other("float array length overflows usize"))?;
        // Enforces the configured byte limit before allocating.
        decoder.claim_container_read::<f32>(len)?;
        let mut v = vec![0.0f32; len];
        // SAFETY: the buffer is exactly len * 4 bytes and any bit pattern is a valid f32.
        let bytes = unsafe { std::slice::from_raw_parts_mut(v.as_mut_ptr() as *mut u8, len * 4) };
        decoder.reader().read(bytes)?;
        Ok(F32s(v))
    }
}

bincode::impl_borrow_decode!(F32s);
