//! Fuzzes the one decoder with arbitrary bytes, as every message kind: it must return
//! an error or a validated message, never panic, never allocate past the limits.
//!   cargo fuzz run decode          (from fuzz/, with cargo-fuzz installed)
//! On the stable toolchain, `navrl chaos fuzz` fuzzes every decoder (this one included).
#![no_main]

use libfuzzer_sys::fuzz_target;
use navrl_proto::{decode, Dims, SampleBatch, SampleRequest, SensorFrame, Stats, TransitionBatch, Weights, Command};

fuzz_target!(|data: &[u8]| {
    let d = Dims { obs_dim: 72, act_dim: 2 };
    let _ = decode::<TransitionBatch>(data, &d);
    let _ = decode::<SampleRequest>(data, &d);
    let _ = decode::<SampleBatch>(data, &d);
    let _ = decode::<Weights>(data, &d);
    let _ = decode::<Stats>(data, &d);
    let _ = decode::<SensorFrame>(data, &d);
    let _ = decode::<Command>(data, &d);
    // Also behind a valid header, so the fuzzer reaches the bodies quickly.
    if data.len() > 1 {
        let mut framed = navrl_proto::codec::MAGIC.to_vec();
        framed.extend_from_slice(&navrl_proto::codec::SCHEMA_VERSION.to_le_bytes());
        framed.push(1 + data[0] % 7);
        framed.push(0);
        framed.extend_from_slice(&data[1..]);
        let _ = decode::<TransitionBatch>(&framed, &d);
        let _ = decode::<Weights>(&framed, &d);
        let _ = decode::<SampleBatch>(&framed, &d);
        let _ = decode::<Stats>(&framed, &d);
    }
});
